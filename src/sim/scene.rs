//! Virtual-cell physics stub (scene), filled by the simulation-physics work.
