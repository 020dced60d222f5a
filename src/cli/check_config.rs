//! `cellcal check-config`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct CheckConfigArgs {}

/// Runs the command (stub).
pub fn run(args: &CheckConfigArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
