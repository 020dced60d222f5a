//! `cellcal solve circle|edge|laser-beam|three-plane|blisk|beams`.

use super::CliError;

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct CircleArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct EdgeArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct LaserBeamArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct ThreePlaneArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct BliskArgs {}

/// Arguments (stub).
#[derive(Debug, clap::Args)]
pub struct BeamsArgs {}

/// Runs the command (stub).
pub fn run_circle(args: &CircleArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_edge(args: &EdgeArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_laser_beam(args: &LaserBeamArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_three_plane(args: &ThreePlaneArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_blisk(args: &BliskArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}

/// Runs the command (stub).
pub fn run_beams(args: &BeamsArgs) -> Result<(), CliError> {
    let _ = args;
    Err(CliError::Runtime("not implemented yet".into()))
}
