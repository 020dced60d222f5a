//! `cellcal probe laser|beams`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct ProbeLaserArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct ProbeBeamsArgs {}

/// Runs the command (stub).
pub fn run(args: &ProbeLaserArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_probe_beams(args: &ProbeBeamsArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
