//! Solver stub (laser_beam), filled by the core work.
