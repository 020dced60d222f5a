//! `cellcal solve four-point`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct FourPointArgs {}

/// Runs the command (stub).
pub fn run(args: &FourPointArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
