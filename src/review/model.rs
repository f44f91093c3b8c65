//! The review model shared by the project database (`project`), the review engine (`review`) and
//! the terminal UI (`tui`): a feature as the operator sees it, its status, one committed change,
//! and the `Store` trait the engine persists through (GeoPackage in production, memory in tests).
use crate::error::Result;
use crate::model::Geometry;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Review status of a feature. `Deleted` is a tombstone (a merged-away fragment, a deleted
/// feature): rows are never removed, so the log and undo can always restore them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Candidate,
    Confirmed,
    Corrected,
    Rejected,
    Added,
    Deleted,
}

impl Status {
    pub const ALL: [Status; 6] =
        [Status::Candidate, Status::Confirmed, Status::Corrected, Status::Rejected, Status::Added, Status::Deleted];
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Candidate => "candidate",
            Status::Confirmed => "confirmed",
            Status::Corrected => "corrected",
            Status::Rejected => "rejected",
            Status::Added => "added",
            Status::Deleted => "deleted",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.as_str() == s)
    }
}

/// One feature under review. `id` is unique across all layers of a project and never reused
/// (a re-label that moves a feature to another layer keeps its id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReviewFeature {
    pub id: i64,
    /// The candidate id from the run (`ll-956a9a15e1`), or `added-<id>` for operator-drawn features.
    pub key: String,
    /// Output class id (`lane_line`, `stop_line`, ... or any class of the rule file).
    pub class: String,
    /// Output layer (`lane_lines`): one GeoPackage table per layer.
    pub layer: String,
    /// Editable attributes: `style`, `color`, `subtype`, `lane`, ...
    pub attributes: BTreeMap<String, String>,
    pub confidence: f64,
    /// Stable rule id that fired (`TW-MOTC/edge_line`); `operator` for added features.
    pub rule: String,
    pub status: Status,
    /// The run the feature came from (`runs.id`).
    pub run_id: i64,
    /// Absolute projected coordinates.
    pub geometry: Geometry,
    /// Along-track station and lateral offset of the centroid (m) at extraction.
    pub station: f64,
    pub offset: f64,
    /// Measured values at extraction (length, width, aspect, points, mean_intensity, and the
    /// cluster feature vector the rule saw), for the side panel and `rules explain`.
    pub evidence: BTreeMap<String, f64>,
}

/// One committed action: every feature it touched, before and after. Applied in one
/// transaction together with its log rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    /// `confirm`, `reject`, `relabel`, `edit`, `move`, `merge`, `extend`, `split`, `delete`, `add`,
    /// and `undo` / `redo` (whose `reverts` names the action undone or redone).
    pub action: String,
    pub operator: String,
    /// RFC 3339 UTC.
    pub time: String,
    pub comment: Option<String>,
    /// For `undo` / `redo`: the `action_id` of the action reverted or re-applied.
    pub reverts: Option<i64>,
    /// (before, after) per touched feature; `before == None` creates it.
    pub features: Vec<(Option<ReviewFeature>, ReviewFeature)>,
}

/// One row of the append-only edit log (one per feature touched by an action).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogEntry {
    pub seq: i64,
    /// Groups the rows of one action.
    pub action_id: i64,
    pub time: String,
    pub operator: String,
    pub feature_id: i64,
    pub action: String,
    pub reverts: Option<i64>,
    pub before: Option<ReviewFeature>,
    pub after: ReviewFeature,
    pub comment: Option<String>,
}

/// The trajectory as stored in a project (for lane-aligned moves and drawing).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StoredTrajectory {
    /// (x, y, heading_deg) per sample, absolute projected coordinates.
    pub samples: Vec<[f64; 3]>,
}

/// Where the engine persists. Every `commit` is durable when it returns (one transaction).
pub trait Store {
    /// All features, tombstones included, ordered by id.
    fn features(&self) -> Result<Vec<ReviewFeature>>;
    /// Writes the `after` state of every feature and the log rows, atomically; returns the action id.
    fn commit(&mut self, change: &Change) -> Result<i64>;
    /// The whole log, oldest first.
    fn log(&self) -> Result<Vec<LogEntry>>;
    /// The next unused feature id.
    fn next_feature_id(&self) -> Result<i64>;
    /// Small persistent key/value state (queue position, layer toggles).
    fn state(&self, key: &str) -> Result<Option<String>>;
    fn set_state(&mut self, key: &str, value: &str) -> Result<()>;
    /// The survey trajectory, if the project has one.
    fn trajectory(&self) -> Result<Option<StoredTrajectory>>;
    /// Output classes of the rule file the run used, with their layers, in rule order: the
    /// re-label menu. (class, layer, linear?) — linear classes are centre lines.
    fn classes(&self) -> Result<Vec<(String, String, bool)>>;
}
