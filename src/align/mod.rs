//! Time alignment of sensor events with the controller pose stream (filled by the sensors work).
