//! Four-point Monte Carlo study (filled by the evaluation work).
