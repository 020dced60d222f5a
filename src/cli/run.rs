//! `cellcal run`: the daemon.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct RunArgs {}

/// Runs the command (stub).
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
