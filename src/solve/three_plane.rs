//! Solver stub (three_plane), filled by the core work.
