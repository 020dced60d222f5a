//! Virtual-cell physics stub (laser), filled by the simulation-physics work.
