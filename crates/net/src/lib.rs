//! The PlaneRecover network with burn (to be written).
