//! Solver stub (ushape), filled by the core work.
