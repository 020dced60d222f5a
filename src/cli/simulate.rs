//! `cellcal simulate`: the virtual cell.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {}

/// Runs the command (stub).
pub fn run(args: &SimulateArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
