//! An in-memory `Store`, for the engine's tests and for dry runs: the same contract as the
//! GeoPackage store (commit = all or nothing, an append-only log) without a file.
use super::model::{Change, LogEntry, ReviewFeature, Store, StoredTrajectory};
use crate::error::{Error, Result};
use std::collections::BTreeMap;

#[derive(Debug, Default, Clone)]
pub struct MemoryStore {
    pub features: BTreeMap<i64, ReviewFeature>,
    pub log: Vec<LogEntry>,
    pub state: BTreeMap<String, String>,
    pub trajectory: Option<StoredTrajectory>,
    pub classes: Vec<(String, String, bool)>,
    /// Makes the next commit fail (to test that a failed commit leaves the session unchanged).
    pub fail_next_commit: bool,
}

impl MemoryStore {
    pub fn new(features: Vec<ReviewFeature>, classes: Vec<(String, String, bool)>) -> Self {
        MemoryStore { features: features.into_iter().map(|f| (f.id, f)).collect(), classes, ..Default::default() }
    }
}

impl Store for MemoryStore {
    fn features(&self) -> Result<Vec<ReviewFeature>> {
        Ok(self.features.values().cloned().collect())
    }

    fn commit(&mut self, change: &Change) -> Result<i64> {
        if self.fail_next_commit {
            self.fail_next_commit = false;
            return Err(Error::Usage("memory store: commit refused (test)".into()));
        }
        let action_id = self.log.last().map_or(1, |e| e.action_id + 1);
        for (before, after) in &change.features {
            self.features.insert(after.id, after.clone());
            self.log.push(LogEntry {
                seq: self.log.len() as i64 + 1,
                action_id,
                time: change.time.clone(),
                operator: change.operator.clone(),
                feature_id: after.id,
                action: change.action.clone(),
                reverts: change.reverts,
                before: before.clone(),
                after: after.clone(),
                comment: change.comment.clone(),
            });
        }
        Ok(action_id)
    }

    fn log(&self) -> Result<Vec<LogEntry>> {
        Ok(self.log.clone())
    }

    fn next_feature_id(&self) -> Result<i64> {
        Ok(self.features.keys().next_back().map_or(1, |k| k + 1))
    }

    fn state(&self, key: &str) -> Result<Option<String>> {
        Ok(self.state.get(key).cloned())
    }

    fn set_state(&mut self, key: &str, value: &str) -> Result<()> {
        self.state.insert(key.to_string(), value.to_string());
        Ok(())
    }

    fn trajectory(&self) -> Result<Option<StoredTrajectory>> {
        Ok(self.trajectory.clone())
    }

    fn classes(&self) -> Result<Vec<(String, String, bool)>> {
        Ok(self.classes.clone())
    }
}
