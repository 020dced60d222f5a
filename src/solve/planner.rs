//! Solver stub (planner), filled by the core work.
