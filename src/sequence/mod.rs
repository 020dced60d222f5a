//! The robot-side sequence of each procedure, defined once: its moves, waits and
//! messages. The virtual controller executes it and `cellcal rapid generate` writes it
//! out as a RAPID module (filled by the virtual-cell work).
