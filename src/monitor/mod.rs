//! `tempo monitor`: train the recurrent progress monitor on demonstrations, calibrate it per task,
//! and diagnose it (docs/MONITOR.md).

pub mod calibrate;
pub mod features;
pub mod schedule;
pub mod sequences;
pub mod train;

pub use calibrate::{CALIBRATION_FORMAT, CalibrateArgs, Calibration, TaskCalibration};
pub use schedule::{DecisionPoint, schedule};
pub use train::{TrainArgs, TrainSummary};
