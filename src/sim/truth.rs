//! Virtual-cell physics stub (truth), filled by the simulation-physics work.
