//! `cellcal rapid generate`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct RapidGenerateArgs {}

/// Runs the command (stub).
pub fn run(args: &RapidGenerateArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
