//! `cellcal evaluate laser-tool|three-plane|blisk|ushape-tool|ushape-object`: the
//! virtual-cell studies (stub, filled by the virtual-cell work).

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct EvalCellArgs {}

/// Runs the study of one procedure (stub).
pub fn run(procedure: &str, args: &EvalCellArgs) -> Result<(), CliError> {
    let _ = (procedure, args);
    Err(CliError::Runtime("not implemented yet".into()))
}
