//! The labelling server (to be written).
