//! The `export` layer: every deliverable written from the one internal feature model
//! (`model::Candidate`) and the classified cloud — GeoJSON (`geojson`), one ESRI shapefile per
//! layer (`shapefile`), the classified LAS/LAZ with its class lookup (`las`). PCD lives in
//! `io::pcd` because it is also a stage input format. (`report.json` is written by the pipeline.)
pub mod geojson;
pub mod las;
pub mod shapefile;

use crate::model::{Candidate, Geometry};

/// What a reviewed map adds to each candidate it exports: the project's feature id and the
/// review status (`confirmed`, `corrected`, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct ReviewFields {
    pub fid: i64,
    pub status: String,
    /// Operator-set attributes (empty when unset): marking subtype and lane assignment.
    pub subtype: String,
    pub lane: String,
}

/// Decimal places of every written coordinate and measure: millimetres for metres, and as many
/// for confidence and degrees. One constant so GeoJSON and the `.dbf` agree.
pub const DECIMALS: usize = 3;

/// Rounds to `DECIMALS` places (and turns `-0` into `0`) so printed numbers are byte-stable.
pub fn round_fixed(value: f64) -> f64 {
    let scale = 10f64.powi(DECIMALS as i32);
    let rounded = (value * scale).round() / scale;
    if rounded == 0.0 { 0.0 } else { rounded }
}

/// Checks that a candidate can be written by every exporter: finite numbers, a line of at least
/// two vertices, a closed ring of at least four. The message names the offending field.
pub fn validate(candidate: &Candidate) -> Result<(), String> {
    let measures = [
        ("confidence", candidate.confidence),
        ("length", candidate.length),
        ("width", candidate.width),
        ("aspect", candidate.aspect),
        ("heading_deg", candidate.heading_deg),
        ("mean_intensity", candidate.mean_intensity),
        ("station", candidate.station),
        ("offset", candidate.offset),
    ];
    for (name, value) in measures {
        if !value.is_finite() {
            return Err(format!("field `{name}` is not a finite number ({value})"));
        }
    }
    if !(0.0..=1.0).contains(&candidate.confidence) {
        return Err(format!("field `confidence` must be within 0–1, found {}", candidate.confidence));
    }
    if candidate.id.is_empty() {
        return Err("field `id` is empty".to_string());
    }
    let points = candidate.geometry.points();
    if let Some(k) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(format!("geometry vertex {k} is not finite ({:?})", points[k]));
    }
    match &candidate.geometry {
        Geometry::LineString(p) if p.len() < 2 => {
            Err(format!("geometry: a LineString needs at least 2 vertices, this one has {}", p.len()))
        }
        Geometry::Polygon(p) if p.len() < 4 => {
            Err(format!("geometry: a Polygon ring needs at least 4 vertices (closed), this one has {}", p.len()))
        }
        Geometry::Polygon(p) if p.first() != p.last() => {
            Err("geometry: the Polygon ring is not closed (first vertex must be repeated last)".to_string())
        }
        _ => Ok(()),
    }
}

/// `candidate 7 (`ll-3f2a`)`: how errors about one candidate name it.
pub(crate) fn candidate_place(index: usize, candidate: &Candidate) -> String {
    format!("candidate {index} (`{}`)", candidate.id)
}
