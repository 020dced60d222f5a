//! Beam edge filtering: polarity, debounce, gap detection (filled by the sensors work).
