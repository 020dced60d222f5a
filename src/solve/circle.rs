//! Solver stub (circle), filled by the core work.
