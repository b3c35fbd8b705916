//! Placeholder until the CSV reader lands.
use super::file_error::RoadFileError;
/// A CSV profile.
#[derive(Debug)]
pub struct Profile;
impl Profile {
    /// Opens a file.
    pub fn open(p: &std::path::Path) -> Result<Self, RoadFileError> {
        Err(RoadFileError(format!("{}: not yet", p.display())))
    }
    /// z(x)
    pub fn z(&self, _x: f64) -> f64 {
        0.0
    }
    /// start
    pub fn x_start(&self) -> f64 {
        0.0
    }
    /// end
    pub fn x_end(&self) -> f64 {
        0.0
    }
}
