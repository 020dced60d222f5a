//! Evaluation studies (chapter V of the report): Monte Carlo of the four-point method and
//! the virtual-cell studies, with their tables and SVG plots. Pure computation apart from
//! the plot writer, which takes a path from the CLI.
pub mod cell_study;
pub mod figures;
pub mod fourpoint;
pub mod plot;
