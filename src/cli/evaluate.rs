//! `cellcal evaluate ...`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct EvalFourPointArgs {}

/// Runs the command (stub).
pub fn run(args: &EvalFourPointArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
