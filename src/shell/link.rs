//! Controller link: TCP server/client roles (filled by the daemon work).
