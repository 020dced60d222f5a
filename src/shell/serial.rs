//! OPTEX laser over tokio-serial (filled by the sensors work).
