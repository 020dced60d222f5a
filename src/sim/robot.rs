//! Virtual-cell physics stub (robot), filled by the simulation-physics work.
