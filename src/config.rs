//! cellcal.toml: typed, unit-suffixed keys, `deny_unknown_fields` (filled by the daemon work).
