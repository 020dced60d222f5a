//! SVG plots (filled by the evaluation work).
