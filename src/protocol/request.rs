//! Request parsing (filled by the procedures work).
