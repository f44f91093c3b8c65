//! `report.json`: what a run read (with content hashes), which rules and options it used, what
//! each stage did (time, points, cache hits), the Otsu thresholds, the feature counts.
use super::profile::Profile;
use crate::steps::intensity::IntensityModel;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Serialize)]
pub struct InputReport {
    pub path: String,
    pub hash: String,
    /// Points (cloud) or samples (trajectory).
    pub points: u64,
    pub crs: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RulesReport {
    pub path: String,
    pub id: String,
    pub version: String,
    pub hash: String,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct StageReport {
    pub name: String,
    /// Wall seconds spent in the stage, summed over tiles. Two tiles are worked on at once, so
    /// the stages' seconds can add up to more than the run's wall time.
    pub seconds: f64,
    pub points_in: u64,
    pub points_out: u64,
    pub cache_hits: u64,
    pub cache_misses: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub tool: String,
    pub cloud: InputReport,
    pub trajectory: InputReport,
    pub rules: RulesReport,
    pub profile: Profile,
    pub tiles: usize,
    pub far_points: u64,
    pub stages: Vec<StageReport>,
    /// Per tile: the Otsu threshold, between-class variance and range bands.
    pub intensity: Vec<IntensityModel>,
    /// Per tile: median along-track spacing of scan lines on the paint (m), which sets the
    /// along-track clustering tolerance and the fill-ratio cell.
    pub scan_line_spacing: Vec<f64>,
    pub counts: BTreeMap<String, u64>,
    pub features: usize,
    pub seconds: f64,
    pub points_per_second: f64,
    pub warnings: Vec<String>,
    pub cache_dir: Option<String>,
}
