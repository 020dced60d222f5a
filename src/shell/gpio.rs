//! Keyence beams over gpio-cdev, and the EdgeSource trait (filled by the sensors work).
