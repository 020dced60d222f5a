//! Line framing codec (filled by the daemon work).
