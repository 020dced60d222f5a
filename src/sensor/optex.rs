//! OPTEX binary frame codec (filled by the sensors work).
