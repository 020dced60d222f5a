//! Solver stub (blisk), filled by the core work.
