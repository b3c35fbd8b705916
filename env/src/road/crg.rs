//! Placeholder until the OpenCRG reader lands.
use super::file_error::RoadFileError;
/// An OpenCRG file.
#[derive(Debug)]
pub struct Crg;
impl Crg {
    /// Opens a file.
    pub fn open(p: &std::path::Path) -> Result<Self, RoadFileError> {
        Err(RoadFileError(format!("{}: not yet", p.display())))
    }
    /// z(x)
    pub fn z(&self, _u: f64, _v: f64) -> f64 {
        0.0
    }
    /// start
    pub fn u_start(&self) -> f64 {
        0.0
    }
    /// end
    pub fn u_end(&self) -> f64 {
        0.0
    }
}
