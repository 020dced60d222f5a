//! The RAPID module generator (filled by the virtual-cell work).
