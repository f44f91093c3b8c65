//! Candidate features: the one internal model every output (GeoJSON, shapefile, LAS classes, PCD,
//! the project database) is written from.
use serde::{Deserialize, Serialize};

/// The marking classes outputs use. Their ids (`as_str`) are stable public names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkingClass {
    LaneLine,
    StopLine,
    CrosswalkLine,
    GuidingLine,
    Arrow,
    Text,
}

impl MarkingClass {
    pub const ALL: [MarkingClass; 6] = [
        MarkingClass::LaneLine,
        MarkingClass::StopLine,
        MarkingClass::CrosswalkLine,
        MarkingClass::GuidingLine,
        MarkingClass::Arrow,
        MarkingClass::Text,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            MarkingClass::LaneLine => "lane_line",
            MarkingClass::StopLine => "stop_line",
            MarkingClass::CrosswalkLine => "crosswalk_line",
            MarkingClass::GuidingLine => "guiding_line",
            MarkingClass::Arrow => "arrow",
            MarkingClass::Text => "text",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.as_str() == s)
    }
    /// Position in `ALL`; the LAS user class is `MARKING_BASE + index`.
    pub fn index(self) -> u8 {
        Self::ALL.iter().position(|c| *c == self).unwrap() as u8
    }
    /// LAS classification code written for points of this class (user-definable range ≥ 64).
    pub fn las_class(self) -> u8 {
        super::cloud::class::MARKING_BASE + self.index()
    }
    /// Lane lines are published as centre lines; everything else as footprints.
    pub fn is_linear(self) -> bool {
        matches!(self, MarkingClass::LaneLine)
    }
}

/// Geometry in absolute projected coordinates (x, y, z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Geometry {
    /// A centre line (lane lines).
    LineString(Vec<[f64; 3]>),
    /// One closed outer ring, first point repeated last.
    Polygon(Vec<[f64; 3]>),
}

impl Geometry {
    pub fn points(&self) -> &[[f64; 3]] {
        match self {
            Geometry::LineString(p) | Geometry::Polygon(p) => p,
        }
    }
}

/// One classified candidate feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Stable id: derived from the class and the rounded geometry, so re-runs give the same id.
    pub id: String,
    pub class: MarkingClass,
    /// Output layer name declared by the rule file (e.g. `lane_lines`).
    pub layer: String,
    pub confidence: f64,
    /// Stable id of the rule that fired.
    pub rule: String,
    /// Standard id of the rule file (e.g. `TW-MOTC`).
    pub standard: String,
    pub length: f64,
    pub width: f64,
    pub aspect: f64,
    /// Heading of the long axis, degrees clockwise from grid north, in [0, 180).
    pub heading_deg: f64,
    pub points: u64,
    pub mean_intensity: f64,
    /// Lane lines: solid | dashed | double.
    pub style: Option<String>,
    /// Lane lines: white | yellow where the data tells.
    pub color: Option<String>,
    pub geometry: Geometry,
    /// Station (along-track distance, m) of the centroid, for ordering and review.
    pub station: f64,
    /// Lateral offset of the centroid from the trajectory (m, left positive).
    pub offset: f64,
}
