//! `tempo monitor`: train the recurrent progress monitor on demonstrations, calibrate it per task,
//! and diagnose it (docs/MONITOR.md).

pub mod calibrate;
pub mod features;
#[cfg(feature = "burn")]
pub mod palindrome;
#[cfg(feature = "burn")]
pub mod replay;
pub mod schedule;
#[cfg(feature = "burn")]
pub mod sequences;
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
