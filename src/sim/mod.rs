//! The virtual cell (filled by the virtual-cell work).
