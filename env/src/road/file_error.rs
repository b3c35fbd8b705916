//! Placeholder until the road-file readers land.
/// An error reading a road file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct RoadFileError(pub String);
