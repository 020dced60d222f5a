//! Reply formatting (filled by the procedures work).
