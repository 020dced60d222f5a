//! Virtual-cell physics stub (beams), filled by the simulation-physics work.
