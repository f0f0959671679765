//! `tempo monitor`: train, calibrate and diagnose the recurrent progress monitor.

mod calibrate;
mod diagnose;
mod train;

/// What to do with the monitor.
#[derive(clap::Subcommand)]
pub enum Monitor {
    /// Trains the RPM in burn on demonstration decision sequences; writes the monitor folder
    /// (rpm.safetensors, rpm.bpk, monitor.json) and per-epoch checkpoints (resumable).
    Train(train::Train),
    /// Diagnostics of the monitor.
    Diagnose {
        #[command(subcommand)]
        what: diagnose::Diagnose,
    },
    /// Fits kappa_task per task on demonstrations and writes the calibration file.
    Calibrate(calibrate::Calibrate),
}

impl Monitor {
    /// Runs the command chosen.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            Monitor::Train(c) => c.run(),
            Monitor::Diagnose { what } => what.run(),
            Monitor::Calibrate(c) => c.run(),
        }
    }
}
