//! Solver stub (lines), filled by the core work.
