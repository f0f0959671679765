//! `tempo monitor`: train the recurrent progress monitor on demonstrations, calibrate it per task,
//! and diagnose it (docs/MONITOR.md).

pub mod calibrate;
pub mod features;
#[cfg(feature = "burn")]
pub mod palindrome;
pub mod precision;
#[cfg(feature = "burn")]
pub mod precision_traces;
#[cfg(feature = "burn")]
pub mod replay;
pub mod schedule;
#[cfg(feature = "burn")]
pub mod sequences;
pub mod shadow;
#[cfg(feature = "burn")]
pub mod traces;
#[cfg(feature = "burn")]
pub mod train;

#[cfg(feature = "burn")]
pub use calibrate::CalibrateArgs;
pub use calibrate::{CALIBRATION_FORMAT, Calibration, TaskCalibration};
pub use schedule::{DecisionPoint, schedule};
#[cfg(feature = "burn")]
pub use train::{TrainArgs, TrainSummary};
