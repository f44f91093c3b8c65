//! A review session: the queue (least sure first), the cursor, layer visibility, and every
//! action an operator takes — each turned into one `Change`, committed to the store before the
//! in-memory state follows, so a crash can lose nothing that was acknowledged. Undo and redo are
//! actions too (logged, never erasing history); their stacks are rebuilt from the log on open.
use super::geom;
use super::model::{Change, ReviewFeature, Status, Store, StoredTrajectory};
use super::snap::{SnapIndex, SnapOptions};
use crate::error::{Error, Result};
use crate::model::Geometry;
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// An output class of the rule file: the re-label menu's entries.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassDef {
    pub class: String,
    pub layer: String,
    /// Published as a centre line (lane lines) rather than a footprint.
    pub linear: bool,
}

/// One action on the undo or redo stack.
#[derive(Debug, Clone)]
struct Recorded {
    action_id: i64,
    action: String,
    features: Vec<(Option<ReviewFeature>, ReviewFeature)>,
}

/// Where a feature moves: in grid metres, or along/across the trajectory at the feature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Move {
    Grid { dx: f64, dy: f64 },
    Track { along: f64, across: f64 },
}

pub struct Session<S: Store> {
    store: S,
    operator: String,
    features: Vec<ReviewFeature>,
    position: HashMap<i64, usize>,
    queue: Vec<i64>,
    cursor: usize,
    hidden: BTreeSet<String>,
    undo: Vec<Recorded>,
    redo: Vec<Recorded>,
    classes: Vec<ClassDef>,
    track: Option<StoredTrajectory>,
    snap: Option<SnapIndex>,
    pub snap_options: SnapOptions,
    comment: Option<String>,
    clock: fn() -> String,
}

/// The state keys a session keeps in the store.
const CURSOR_KEY: &str = "review.cursor";
const HIDDEN_KEY: &str = "review.hidden_layers";

impl<S: Store> Session<S> {
    /// Opens a session: loads the features, rebuilds the queue, the undo/redo stacks from the log,
    /// and resumes at the feature the last session was on.
    pub fn open(store: S, operator: &str) -> Result<Self> {
        let mut features = store.features()?;
        features.sort_by_key(|f| f.id);
        let classes = store
            .classes()?
            .into_iter()
            .map(|(class, layer, linear)| ClassDef { class, layer, linear })
            .collect::<Vec<_>>();
        let track = store.trajectory()?;
        let hidden: BTreeSet<String> = store
            .state(HIDDEN_KEY)?
            .map(|s| s.split(',').filter(|x| !x.is_empty()).map(str::to_string).collect())
            .unwrap_or_default();
        let mut s = Session {
            store,
            operator: operator.to_string(),
            position: HashMap::new(),
            features,
            queue: Vec::new(),
            cursor: 0,
            hidden,
            undo: Vec::new(),
            redo: Vec::new(),
            classes,
            track,
            snap: None,
            snap_options: SnapOptions::default(),
            comment: None,
            clock: now_rfc3339,
        };
        s.reindex();
        s.rebuild_stacks()?;
        s.rebuild_queue();
        if let Some(id) = s.store.state(CURSOR_KEY)?.and_then(|v| v.parse::<i64>().ok())
            && let Some(i) = s.queue.iter().position(|q| *q == id)
        {
            s.cursor = i;
        }
        Ok(s)
    }

    /// Marking points for snapping (from the run's `markings.pcd`).
    pub fn set_snap_index(&mut self, index: SnapIndex) {
        self.snap = Some(index);
    }

    pub fn has_snap_index(&self) -> bool {
        self.snap.as_ref().is_some_and(|s| !s.is_empty())
    }

    /// A fixed clock, so tests and audits can compare logs byte for byte.
    pub fn set_clock(&mut self, clock: fn() -> String) {
        self.clock = clock;
    }

    /// A comment attached to the next action only.
    pub fn set_comment(&mut self, comment: Option<String>) {
        self.comment = comment;
    }

    pub fn operator(&self) -> &str {
        &self.operator
    }

    pub fn store(&self) -> &S {
        &self.store
    }

    pub fn into_store(self) -> S {
        self.store
    }

    pub fn classes(&self) -> &[ClassDef] {
        &self.classes
    }

    pub fn trajectory(&self) -> Option<&StoredTrajectory> {
        self.track.as_ref()
    }

    /// All features (tombstones included), by id.
    pub fn features(&self) -> &[ReviewFeature] {
        &self.features
    }

    pub fn feature(&self, id: i64) -> Option<&ReviewFeature> {
        self.position.get(&id).map(|&i| &self.features[i])
    }

    // ----- queue and navigation -----

    /// Feature ids in review order: least confident first; tombstones and hidden layers left out.
    pub fn queue(&self) -> &[i64] {
        &self.queue
    }

    pub fn cursor(&self) -> usize {
        self.cursor
    }

    pub fn current(&self) -> Option<&ReviewFeature> {
        self.queue.get(self.cursor).and_then(|id| self.feature(*id))
    }

    pub fn next_in_queue(&mut self) -> Result<()> {
        if self.cursor + 1 < self.queue.len() {
            self.cursor += 1;
        }
        self.save_cursor()
    }

    pub fn prev_in_queue(&mut self) -> Result<()> {
        self.cursor = self.cursor.saturating_sub(1);
        self.save_cursor()
    }

    /// The next feature still `candidate` after the cursor (wrapping); stays put when none is left.
    pub fn next_unreviewed(&mut self) -> Result<bool> {
        let n = self.queue.len();
        for k in 1..=n {
            let i = (self.cursor + k) % n;
            if self.feature(self.queue[i]).is_some_and(|f| f.status == Status::Candidate) {
                self.cursor = i;
                self.save_cursor()?;
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Puts the cursor on feature `id` (showing its layer if it was hidden).
    pub fn jump(&mut self, id: i64) -> Result<()> {
        let f = self.feature(id).ok_or_else(|| Error::Usage(format!("no feature with id {id}")))?;
        if f.status == Status::Deleted {
            return Err(Error::Usage(format!("feature {id} was deleted (undo to restore it)")));
        }
        let layer = f.layer.clone();
        if self.hidden.remove(&layer) {
            self.save_hidden()?;
            self.rebuild_queue();
        }
        self.cursor = self.queue.iter().position(|q| *q == id).unwrap_or(0);
        self.save_cursor()
    }

    fn save_cursor(&mut self) -> Result<()> {
        if let Some(id) = self.queue.get(self.cursor).copied() {
            self.store.set_state(CURSOR_KEY, &id.to_string())?;
        }
        Ok(())
    }

    /// (layer, visible, live feature count), in class order then any other layer.
    pub fn layers(&self) -> Vec<(String, bool, usize)> {
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for f in self.features.iter().filter(|f| f.status != Status::Deleted) {
            *counts.entry(f.layer.as_str()).or_default() += 1;
        }
        let mut order: Vec<String> = Vec::new();
        for c in &self.classes {
            if !order.contains(&c.layer) {
                order.push(c.layer.clone());
            }
        }
        for l in counts.keys() {
            if !order.iter().any(|o| o == l) {
                order.push(l.to_string());
            }
        }
        order
            .into_iter()
            .map(|l| (l.clone(), !self.hidden.contains(&l), counts.get(l.as_str()).copied().unwrap_or(0)))
            .collect()
    }

    pub fn is_visible(&self, layer: &str) -> bool {
        !self.hidden.contains(layer)
    }

    pub fn toggle_layer(&mut self, layer: &str) -> Result<()> {
        if !self.hidden.remove(layer) {
            self.hidden.insert(layer.to_string());
        }
        self.save_hidden()?;
        let current = self.current().map(|f| f.id);
        self.rebuild_queue();
        self.cursor = current
            .and_then(|id| self.queue.iter().position(|q| *q == id))
            .unwrap_or(0)
            .min(self.queue.len().saturating_sub(1));
        self.save_cursor()
    }

    fn save_hidden(&mut self) -> Result<()> {
        let v: Vec<&str> = self.hidden.iter().map(String::as_str).collect();
        self.store.set_state(HIDDEN_KEY, &v.join(","))
    }

    fn reindex(&mut self) {
        self.position = self.features.iter().enumerate().map(|(i, f)| (f.id, i)).collect();
    }

    fn rebuild_queue(&mut self) {
        let mut q: Vec<&ReviewFeature> =
            self.features.iter().filter(|f| f.status != Status::Deleted && !self.hidden.contains(&f.layer)).collect();
        // Least sure first; operator-drawn features last; ties by id so the order is stable.
        q.sort_by(|a, b| {
            (a.status == Status::Added)
                .cmp(&(b.status == Status::Added))
                .then(a.confidence.total_cmp(&b.confidence))
                .then(a.id.cmp(&b.id))
        });
        self.queue = q.into_iter().map(|f| f.id).collect();
        if self.cursor >= self.queue.len() {
            self.cursor = self.queue.len().saturating_sub(1);
        }
    }

    /// Live features of visible layers whose bounding box meets `bbox` (minx, miny, maxx, maxy).
    pub fn visible_in(&self, bbox: [f64; 4]) -> impl Iterator<Item = &ReviewFeature> {
        self.features.iter().filter(move |f| {
            if f.status == Status::Deleted || self.hidden.contains(&f.layer) {
                return false;
            }
            let b = geom::bbox(&f.geometry);
            b[0] <= bbox[2] && b[2] >= bbox[0] && b[1] <= bbox[3] && b[3] >= bbox[1]
        })
    }

    /// The live, visible feature nearest to (x, y) within `max_distance` metres.
    pub fn pick(&self, x: f64, y: f64, max_distance: f64) -> Option<i64> {
        self.visible_in([x - max_distance, y - max_distance, x + max_distance, y + max_distance])
            .map(|f| (geom::distance(&f.geometry, x, y), f.id))
            .filter(|(d, _)| *d <= max_distance)
            .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
            .map(|(_, id)| id)
    }

    // ----- actions -----

    fn live(&self, id: i64) -> Result<&ReviewFeature> {
        match self.feature(id) {
            Some(f) if f.status != Status::Deleted => Ok(f),
            Some(_) => Err(Error::Usage(format!("feature {id} was deleted"))),
            None => Err(Error::Usage(format!("no feature with id {id}"))),
        }
    }

    fn corrected(status: Status) -> Status {
        if status == Status::Added { Status::Added } else { Status::Corrected }
    }

    /// Commits `features` (before, after) as one action; the session follows only on success.
    fn apply(&mut self, action: &str, features: Vec<(Option<ReviewFeature>, ReviewFeature)>) -> Result<i64> {
        self.apply_with(action, None, features)
    }

    fn apply_with(
        &mut self,
        action: &str,
        reverts: Option<i64>,
        features: Vec<(Option<ReviewFeature>, ReviewFeature)>,
    ) -> Result<i64> {
        let change = Change {
            action: action.to_string(),
            operator: self.operator.clone(),
            time: (self.clock)(),
            comment: self.comment.take(),
            reverts,
            features,
        };
        let current = self.current().map(|f| f.id);
        let action_id = self.store.commit(&change)?;
        let mut new_ids = false;
        for (_, after) in &change.features {
            match self.position.get(&after.id) {
                Some(&i) => self.features[i] = after.clone(),
                None => {
                    self.features.push(after.clone());
                    new_ids = true;
                }
            }
        }
        if new_ids {
            self.features.sort_by_key(|f| f.id);
            self.reindex();
        }
        let recorded = Recorded { action_id, action: action.to_string(), features: change.features };
        match action {
            "undo" => self.redo.push(recorded),
            "redo" => self.undo.push(recorded),
            _ => {
                self.undo.push(recorded);
                self.redo.clear();
            }
        }
        self.rebuild_queue();
        if let Some(id) = current
            && let Some(i) = self.queue.iter().position(|q| *q == id)
        {
            self.cursor = i;
        }
        self.save_cursor()?;
        Ok(action_id)
    }

    fn with_status(&self, id: i64, status: Status) -> Result<(Option<ReviewFeature>, ReviewFeature)> {
        let before = self.live(id)?.clone();
        let mut after = before.clone();
        after.status = status;
        Ok((Some(before), after))
    }

    /// Confirms a feature as extracted (a corrected or added feature keeps its status).
    pub fn confirm(&mut self, id: i64) -> Result<i64> {
        let f = self.live(id)?;
        let status = match f.status {
            Status::Corrected | Status::Added => f.status,
            _ => Status::Confirmed,
        };
        let change = self.with_status(id, status)?;
        self.apply("confirm", vec![change])
    }

    /// Confirms every `candidate` among `ids` in one action ("confirm all visible in a layer").
    pub fn confirm_all(&mut self, ids: &[i64]) -> Result<usize> {
        let mut changes = Vec::new();
        for &id in ids {
            if self.live(id)?.status == Status::Candidate {
                changes.push(self.with_status(id, Status::Confirmed)?);
            }
        }
        let n = changes.len();
        if n > 0 {
            self.apply("confirm", changes)?;
        }
        Ok(n)
    }

    /// Candidates of `layer` (visible) whose box meets `bbox`: what "confirm all visible" takes.
    pub fn visible_candidates(&self, layer: &str, bbox: [f64; 4]) -> Vec<i64> {
        self.visible_in(bbox).filter(|f| f.layer == layer && f.status == Status::Candidate).map(|f| f.id).collect()
    }

    pub fn reject(&mut self, id: i64) -> Result<i64> {
        let change = self.with_status(id, Status::Rejected)?;
        self.apply("reject", vec![change])
    }

    pub fn delete(&mut self, id: i64) -> Result<i64> {
        let change = self.with_status(id, Status::Deleted)?;
        self.apply("delete", vec![change])
    }

    /// Re-labels a feature as `class` (moving it to that class's layer). Crossing between a
    /// linear and an areal class converts the geometry: a centre line becomes its box (at its
    /// measured width), a footprint its long-axis centre line.
    pub fn relabel(&mut self, id: i64, class: &str) -> Result<i64> {
        let def = self.class_def(class)?.clone();
        let before = self.live(id)?.clone();
        let mut after = before.clone();
        let was_linear = matches!(before.geometry, Geometry::LineString(_));
        after.geometry = match (&before.geometry, def.linear) {
            (Geometry::LineString(l), false) if l.len() >= 2 => {
                let width = before.evidence.get("width").copied().filter(|w| *w > 0.0).unwrap_or(0.15);
                geom::buffer_line(l, width)
            }
            (Geometry::Polygon(r), true) => geom::centre_line(r),
            (g, _) => g.clone(),
        };
        if was_linear && !def.linear {
            after.attributes.remove("style");
        }
        after.class = def.class;
        after.layer = def.layer;
        after.status = Self::corrected(before.status);
        self.apply("relabel", vec![(Some(before), after)])
    }

    fn class_def(&self, class: &str) -> Result<&ClassDef> {
        self.classes.iter().find(|c| c.class == class).ok_or_else(|| {
            let names: Vec<&str> = self.classes.iter().map(|c| c.class.as_str()).collect();
            let hint =
                crate::util::did_you_mean(class, &names).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default();
            Error::Usage(format!("unknown class `{class}`{hint}; classes: {}", names.join(", ")))
        })
    }

    /// Sets (or with `None` removes) an attribute: style, color, subtype, lane, ...
    pub fn set_attribute(&mut self, id: i64, key: &str, value: Option<&str>) -> Result<i64> {
        let before = self.live(id)?.clone();
        let mut after = before.clone();
        match value {
            Some(v) => after.attributes.insert(key.to_string(), v.to_string()),
            None => after.attributes.remove(key),
        };
        if after.attributes == before.attributes {
            return Err(Error::Usage(format!("{key} is already {}", value.unwrap_or("unset"))));
        }
        after.status = Self::corrected(before.status);
        self.apply("edit", vec![(Some(before), after)])
    }

    /// Unit direction of the trajectory nearest to (x, y), if the project has one.
    pub fn track_direction(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let t = self.track.as_ref()?;
        let s = t.samples.iter().min_by(|a, b| {
            ((a[0] - x).powi(2) + (a[1] - y).powi(2)).total_cmp(&((b[0] - x).powi(2) + (b[1] - y).powi(2)))
        })?;
        // heading: degrees clockwise from grid north.
        let h = s[2].to_radians();
        Some([h.sin(), h.cos()])
    }

    /// The grid displacement of `mv` at (x, y).
    fn displacement(&self, mv: Move, at: [f64; 2]) -> Result<[f64; 2]> {
        match mv {
            Move::Grid { dx, dy } => Ok([dx, dy]),
            Move::Track { along, across } => {
                let u = self.track_direction(at[0], at[1]).ok_or_else(|| {
                    Error::Usage("this project has no trajectory: lane-aligned moves need one".into())
                })?;
                // across is positive to the left of the direction of travel.
                Ok([along * u[0] - across * u[1], along * u[1] + across * u[0]])
            }
        }
    }

    /// Moves a whole feature; with `snap`, then centres it on the marking points under it.
    pub fn translate(&mut self, id: i64, mv: Move, snap: bool) -> Result<i64> {
        let before = self.live(id)?.clone();
        let d = self.displacement(mv, geom::centroid(&before.geometry))?;
        let mut g = geom::translate(&before.geometry, d[0], d[1]);
        if snap && let Some(idx) = &self.snap {
            let s = idx.snap_shift(&g, &self.snap_options);
            g = geom::translate(&g, s[0], s[1]);
        }
        let mut after = before.clone();
        after.geometry = g;
        after.status = Self::corrected(before.status);
        self.apply("move", vec![(Some(before), after)])
    }

    /// Moves vertex `vertex`; with `snap`, attracted to the nearest marking points (across the
    /// line only, for a centre line).
    pub fn move_vertex(&mut self, id: i64, vertex: usize, mv: Move, snap: bool) -> Result<i64> {
        let before = self.live(id)?.clone();
        let v = geom::vertex(&before.geometry, vertex)
            .ok_or_else(|| Error::Usage(format!("feature {id} has no vertex {vertex}")))?;
        let d = self.displacement(mv, [v[0], v[1]])?;
        let mut to = [v[0] + d[0], v[1] + d[1]];
        if snap && let Some(idx) = &self.snap {
            let dir = match &before.geometry {
                Geometry::LineString(l) => line_direction_at(l, vertex),
                Geometry::Polygon(_) => None,
            };
            to = idx.snap_vertex(to, dir, &self.snap_options);
        }
        let mut after = before.clone();
        after.geometry = geom::set_vertex(&before.geometry, vertex, to);
        after.status = Self::corrected(before.status);
        self.apply("move", vec![(Some(before), after)])
    }

    /// Merges fragment `other` into `id` (two centre lines joined across their gap, or two
    /// footprints replaced by the box of both); `other` becomes a tombstone.
    pub fn merge(&mut self, id: i64, other: i64) -> Result<i64> {
        if id == other {
            return Err(Error::Usage("merge needs two different features".into()));
        }
        let a = self.live(id)?.clone();
        let b = self.live(other)?.clone();
        if a.class != b.class {
            return Err(Error::Usage(format!(
                "feature {id} is a {} and {other} a {}: re-label one first",
                a.class, b.class
            )));
        }
        let geometry = match (&a.geometry, &b.geometry) {
            (Geometry::LineString(_), Geometry::LineString(_)) => geom::join_lines(&a.geometry, &b.geometry),
            (Geometry::Polygon(ra), Geometry::Polygon(rb)) => {
                let mut all = ra.clone();
                all.extend(rb.iter().copied());
                let line = geom::centre_line(&all);
                let width = a
                    .evidence
                    .get("width")
                    .copied()
                    .unwrap_or(0.3)
                    .max(b.evidence.get("width").copied().unwrap_or(0.3));
                Some(geom::buffer_line(line.points(), width))
            }
            _ => None,
        }
        .ok_or_else(|| Error::Usage("these two features can't be merged".into()))?;
        let mut merged = a.clone();
        merged.geometry = geometry;
        merged.status = Self::corrected(a.status);
        merged.attributes.insert("merged_from".into(), format!("{},{}", a.id, b.id));
        let mut gone = b.clone();
        gone.status = Status::Deleted;
        gone.attributes.insert("merged_into".into(), a.id.to_string());
        self.apply("merge", vec![(Some(a), merged), (Some(b), gone)])
    }

    /// Extends a centre line beyond its end (or start) by `distance` m, across a scan gap;
    /// with `snap`, the new end vertex is attracted to the paint.
    pub fn extend(&mut self, id: i64, at_end: bool, distance: f64, snap: bool) -> Result<i64> {
        let before = self.live(id)?.clone();
        let mut g = geom::extend(&before.geometry, at_end, distance)
            .ok_or_else(|| Error::Usage(format!("feature {id} is not a line: only lines extend")))?;
        if snap && let Some(idx) = &self.snap {
            let n = geom::vertex_count(&g);
            let i = if at_end { n - 1 } else { 0 };
            if let (Geometry::LineString(l), Some(v)) = (&g, geom::vertex(&g, i)) {
                let to = idx.snap_vertex([v[0], v[1]], line_direction_at(l, i), &self.snap_options);
                g = geom::set_vertex(&g, i, to);
            }
        }
        let mut after = before.clone();
        after.geometry = g;
        after.status = Self::corrected(before.status);
        self.apply("extend", vec![(Some(before), after)])
    }

    /// Splits a centre line at vertex `at` (or at its middle): the first part keeps the id, the
    /// second becomes a new feature. Returns the new feature's id.
    pub fn split(&mut self, id: i64, at: Option<usize>) -> Result<i64> {
        let before = self.live(id)?.clone();
        let (g1, g2) = match at {
            Some(i) => geom::split_line(&before.geometry, i),
            None => geom::split_line_middle(&before.geometry),
        }
        .ok_or_else(|| Error::Usage(format!("feature {id} can't be split there (lines split at an inner vertex)")))?;
        let new_id = self.store.next_feature_id()?.max(self.features.last().map_or(1, |f| f.id + 1));
        let mut first = before.clone();
        first.geometry = g1;
        first.status = Self::corrected(before.status);
        let mut second = first.clone();
        second.id = new_id;
        second.key = format!("{}/split-{new_id}", before.key);
        second.geometry = g2;
        second.attributes.insert("split_from".into(), before.id.to_string());
        self.apply("split", vec![(Some(before), first), (None, second)])?;
        Ok(new_id)
    }

    /// Adds a feature the extraction missed (status `added`). Returns its id.
    pub fn add(&mut self, class: &str, geometry: Geometry) -> Result<i64> {
        let def = self.class_def(class)?.clone();
        let geometry = match (geometry, def.linear) {
            (Geometry::Polygon(r), true) => geom::centre_line(&r),
            (g, _) => g,
        };
        let id = self.store.next_feature_id()?.max(self.features.last().map_or(1, |f| f.id + 1));
        let c = geom::centroid(&geometry);
        let (station, offset) = self.station_offset(c);
        let f = ReviewFeature {
            id,
            key: format!("added-{id}"),
            class: def.class,
            layer: def.layer,
            attributes: BTreeMap::new(),
            confidence: 1.0,
            rule: "operator".into(),
            status: Status::Added,
            run_id: self.features.first().map_or(0, |f| f.run_id),
            geometry,
            station,
            offset,
            evidence: BTreeMap::new(),
        };
        self.apply("add", vec![(None, f)])?;
        Ok(id)
    }

    /// Along-track station and left-positive offset of (x, y) from the stored trajectory
    /// (0, 0 without one); station measured along the polyline of samples.
    fn station_offset(&self, p: [f64; 2]) -> (f64, f64) {
        let Some(t) = &self.track else { return (0.0, 0.0) };
        let (mut best, mut acc) = ((f64::INFINITY, 0.0, 0.0), 0.0);
        for w in t.samples.windows(2) {
            let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
            let l = dx.hypot(dy);
            if l > 0.0 {
                let s = (((p[0] - w[0][0]) * dx + (p[1] - w[0][1]) * dy) / (l * l)).clamp(0.0, 1.0);
                let (qx, qy) = (w[0][0] + s * dx, w[0][1] + s * dy);
                let d = (p[0] - qx).hypot(p[1] - qy);
                if d < best.0 {
                    let side = (dx * (p[1] - w[0][1]) - dy * (p[0] - w[0][0])).signum();
                    best = (d, acc + s * l, side * d);
                }
            }
            acc += l;
        }
        if best.0.is_finite() { (best.1, best.2) } else { (0.0, 0.0) }
    }

    // ----- undo / redo -----

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// Name of the action `undo` would revert.
    pub fn undo_label(&self) -> Option<&str> {
        self.undo.last().map(|r| r.action.as_str())
    }

    pub fn redo_label(&self) -> Option<&str> {
        self.redo.last().map(|r| r.action.as_str())
    }

    /// Reverts the last action (itself logged as `undo`); returns the name of what was undone.
    pub fn undo(&mut self) -> Result<Option<String>> {
        let Some(last) = self.undo.last().cloned() else { return Ok(None) };
        let mut features = Vec::new();
        for (before, after) in &last.features {
            let current = self.feature(after.id).cloned().unwrap_or_else(|| after.clone());
            let restored = match before {
                Some(b) => b.clone(),
                None => {
                    let mut t = after.clone();
                    t.status = Status::Deleted;
                    t
                }
            };
            features.push((Some(current), restored));
        }
        self.undo.pop();
        if let Err(e) = self.apply_with("undo", Some(last.action_id), features) {
            self.undo.push(last);
            return Err(e);
        }
        // apply_with pushed the undo action onto `redo`; keep the original there instead.
        if let Some(r) = self.redo.last_mut() {
            *r = last.clone();
        }
        Ok(Some(last.action))
    }

    /// Re-applies the last undone action (logged as `redo`).
    pub fn redo(&mut self) -> Result<Option<String>> {
        let Some(last) = self.redo.pop() else { return Ok(None) };
        let mut features = Vec::new();
        for (_, after) in &last.features {
            features.push((self.feature(after.id).cloned(), after.clone()));
        }
        if let Err(e) = self.apply_with("redo", Some(last.action_id), features) {
            self.redo.push(last);
            return Err(e);
        }
        if let Some(r) = self.undo.last_mut() {
            *r = last.clone();
        }
        Ok(Some(last.action))
    }

    /// Replays the log: an ordinary action pushes onto undo (clearing redo), `undo` moves the
    /// action it reverts to redo, `redo` moves it back — so undo works across sessions.
    fn rebuild_stacks(&mut self) -> Result<()> {
        let log = self.store.log()?;
        let mut actions: Vec<Recorded> = Vec::new();
        let mut kinds: Vec<Option<i64>> = Vec::new();
        for e in log {
            if actions.last().is_none_or(|a| a.action_id != e.action_id) {
                actions.push(Recorded { action_id: e.action_id, action: e.action.clone(), features: Vec::new() });
                kinds.push(e.reverts);
            }
            if let Some(a) = actions.last_mut() {
                a.features.push((e.before, e.after));
            }
        }
        let by_id: HashMap<i64, Recorded> = actions.iter().map(|a| (a.action_id, a.clone())).collect();
        let (mut undo, mut redo): (Vec<Recorded>, Vec<Recorded>) = (Vec::new(), Vec::new());
        for (a, reverts) in actions.into_iter().zip(kinds) {
            match (a.action.as_str(), reverts) {
                ("undo", Some(r)) => {
                    if let Some(i) = undo.iter().rposition(|u| u.action_id == r) {
                        redo.push(undo.remove(i));
                    }
                }
                ("redo", Some(r)) => {
                    if let Some(i) = redo.iter().rposition(|u| u.action_id == r) {
                        undo.push(redo.remove(i));
                    } else if let Some(orig) = by_id.get(&r) {
                        undo.push(orig.clone());
                    }
                }
                _ => {
                    undo.push(a);
                    redo.clear();
                }
            }
        }
        self.undo = undo;
        self.redo = redo;
        Ok(())
    }
}

/// Unit direction of a centre line at vertex `i` (the segment through it).
fn line_direction_at(line: &[[f64; 3]], i: usize) -> Option<[f64; 2]> {
    if line.len() < 2 {
        return None;
    }
    let (a, b) = if i + 1 < line.len() {
        (line[i.min(line.len() - 2)], line[i.min(line.len() - 2) + 1])
    } else {
        (line[i - 1], line[i])
    };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    (n > 1e-9).then(|| [dx / n, dy / n])
}

/// Current UTC time as RFC 3339, or `ROADCODE_TIME` when set (reproducible tests).
pub fn now_rfc3339() -> String {
    crate::util::now()
}
