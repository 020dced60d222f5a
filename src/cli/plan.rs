//! `cellcal plan four-point`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct PlanFourPointArgs {}

/// Runs the command (stub).
pub fn run(args: &PlanFourPointArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
