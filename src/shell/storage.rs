//! Atomic result storage and history (filled by the daemon work).
