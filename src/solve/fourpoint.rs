//! Solver stub (fourpoint), filled by the core work.
