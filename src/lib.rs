//! roadcode: mobile-mapping survey data in, HD-map road-marking features out.
//!
//! Data flows one way, and the modules follow it:
//! `io` (LAS/LAZ/PCD/PLY, trajectory) → `steps` (ground, corridor, voxel, outliers, kerb, intensity,
//! cluster) → `features` (per-cluster measurements, the feature registry) → `rules` (the rule
//! language: national standards as compiled programs) → `classify` (candidates, lane-line
//! chains) → `export` (GeoJSON, shapefile, LAS, PCD, report) and `eval` (scores against truth).
//! `pipeline` chains the stages from a processing profile, with tiling and an on-disk cache;
//! `scene` writes synthetic surveys for tests and the demo. The CLI is a thin client of this library.
pub mod assets;
pub mod classify;
pub mod error;
pub mod eval;
pub mod export;
pub mod features;
pub mod io;
pub mod model;
pub mod pipeline;
pub mod project;
pub mod raster;
pub mod review;
pub mod rules;
pub mod scene;
pub mod steps;
pub mod tui;
pub mod util;

pub use error::{Error, Result};
