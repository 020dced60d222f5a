//! Solver stub (edge), filled by the core work.
