//! `cellcal solve …` and `cellcal plan …`: the offline solvers on recorded data.

use super::CliError;
use super::{plan, solve_fourpoint, solve_geometry};

/// `cellcal solve <solver>`.
#[derive(Debug, clap::Subcommand)]
pub enum SolveCommand {
    /// Four-point TCP from flange poses (CSV x,y,z,q1,q2,q3,q4).
    FourPoint(solve_fourpoint::FourPointArgs),
    /// Circle centre through 3 points, or least squares through N (CSV x,y,z).
    Circle(solve_geometry::CircleArgs),
    /// Least-squares edge in a laser scan (CSV s,reading).
    Edge(solve_geometry::EdgeArgs),
    /// The laser beam in the flange frame, as tooldata.
    LaserBeam(solve_geometry::LaserBeamArgs),
    /// The three-plane work object.
    ThreePlane(solve_geometry::ThreePlaneArgs),
    /// The blisk's inner circle as a frame.
    Blisk(solve_geometry::BliskArgs),
    /// The U-tool's beams: crossing, offset, rod axis, recovery, tip.
    Beams(solve_geometry::BeamsArgs),
}

/// `cellcal plan <what>`.
#[derive(Debug, clap::Subcommand)]
pub enum PlanCommand {
    /// Orientations for the four-point method that minimise the TCP uncertainty.
    FourPoint(plan::PlanFourPointArgs),
}

/// Runs `cellcal solve …`.
pub fn run_solve(cmd: &SolveCommand) -> Result<(), CliError> {
    match cmd {
        SolveCommand::FourPoint(a) => solve_fourpoint::run(a),
        SolveCommand::Circle(a) => solve_geometry::run_circle(a),
        SolveCommand::Edge(a) => solve_geometry::run_edge(a),
        SolveCommand::LaserBeam(a) => solve_geometry::run_laser_beam(a),
        SolveCommand::ThreePlane(a) => solve_geometry::run_three_plane(a),
        SolveCommand::Blisk(a) => solve_geometry::run_blisk(a),
        SolveCommand::Beams(a) => solve_geometry::run_beams(a),
    }
}

/// Runs `cellcal plan …`.
pub fn run_plan(cmd: &PlanCommand) -> Result<(), CliError> {
    match cmd {
        PlanCommand::FourPoint(a) => plan::run(a),
    }
}
