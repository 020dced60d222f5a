//! Virtual-cell orchestration stub (cell), filled by the virtual-cell work.
