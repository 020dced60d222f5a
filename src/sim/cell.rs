//! The virtual cell's orchestration: the real daemon, the virtual controller, the
//! simulated sensors behind a pseudo-terminal and the edge pipeline, run as a
//! discrete-event loop in virtual time.

use crate::sequence::SequenceNominal;

/// Where the default nominal data comes from (written into generated modules).
pub const DEFAULT_NOMINAL_SOURCE: &str = "built-in default";

/// The nominal data the committed RAPID modules are generated from.
pub fn default_sequence_nominal() -> SequenceNominal {
    SequenceNominal::default()
}
