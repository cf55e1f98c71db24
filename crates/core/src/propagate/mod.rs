//! Propagating key-frame planes to neighbouring frames.
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PropagateSettings {}
