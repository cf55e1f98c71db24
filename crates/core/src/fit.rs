//! Fitting a labelled region's plane: RANSAC on back-projected depth + normals, least-squares refit.
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct FitSettings {}
