//! Virtual-cell orchestration stub (controller), filled by the virtual-cell work.
