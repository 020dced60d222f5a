//! `cellcal evaluate ...`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct EvalFourPointArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct EvalCellArgs {}

/// Runs the command (stub).
pub fn run(args: &EvalFourPointArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_eval_cell(args: &EvalCellArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

