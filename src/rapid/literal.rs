//! Parsing and formatting of RAPID literals (filled by the core work).
