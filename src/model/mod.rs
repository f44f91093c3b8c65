//! The typed data model every stage shares: point clouds, the vehicle trajectory, the CRS,
//! clusters and candidate features. Raw file formats live in `io`; this is what they read into.
pub mod cloud;
pub mod crs;
pub mod feature;
pub mod trajectory;

pub use cloud::PointCloud;
pub use crs::Crs;
pub use feature::{Candidate, Geometry, MarkingClass};
pub use trajectory::{TrackCoord, TrackIndex, Trajectory, TrajectorySample};
