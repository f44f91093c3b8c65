//! The review UI's state machine: modes (normal, menus, move, extend, draw, prompts), what each
//! `Action` does in each mode, and the view. It drives the engine (`review::Session`) and never
//! touches the terminal, so it is tested with plain key sequences.
use super::keymap::{Action, Key, KeyCodeKey, Keymap};
use super::map::{Backdrop, Palette, View};
use crate::error::Result;
use crate::model::Geometry;
use crate::review::{Move, ReviewFeature, Session, Status, Store, geom};
use crate::rules::RuleSet;

/// Move steps the operator cycles through with `[` / `]` (m).
pub const STEPS: [f64; 7] = [0.01, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0];

/// Editable attributes and the values offered for each (`None` = free text).
pub const ATTRIBUTES: &[(&str, Option<&[&str]>)] = &[
    ("style", Some(&["solid", "dashed", "double"])),
    ("color", Some(&["white", "yellow"])),
    ("subtype", None),
    ("lane", None),
];

#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    Normal,
    Help,
    Relabel {
        selected: usize,
    },
    Attributes {
        selected: usize,
    },
    AttributeValue {
        attribute: usize,
        selected: usize,
    },
    TextInput {
        purpose: TextPurpose,
        input: String,
    },
    Layers {
        selected: usize,
    },
    /// Moving the feature (`vertex: None`) or one vertex by a pending displacement.
    Move {
        vertex: Option<usize>,
        offset: [f64; 2],
    },
    Extend {
        at_end: bool,
        distance: f64,
    },
    /// Drawing a box: the cursor, and the first corner once set.
    Draw {
        cursor: [f64; 2],
        first: Option<[f64; 2]>,
    },
    AddClass {
        geometry: Geometry,
        selected: usize,
    },
    Prompt {
        question: String,
        pending: Pending,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub enum TextPurpose {
    Jump,
    Attribute(usize),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Pending {
    Merge(i64, i64),
    Delete(i64),
}

pub struct App<S: Store> {
    pub session: Session<S>,
    pub keymap: Keymap,
    pub view: View,
    pub mode: Mode,
    pub height_shading: bool,
    pub palette: Palette,
    pub backdrop: Option<Box<dyn Backdrop>>,
    /// Why the raster is missing, shown in the title bar.
    pub backdrop_note: Option<String>,
    pub rules: Option<RuleSet>,
    pub step: usize,
    pub snap: bool,
    /// Moves along/across the trajectory rather than grid east/north.
    pub track_frame: bool,
    pub message: Option<(String, bool)>,
    pub quit: bool,
    pub title: String,
    /// Map size in pixels at the last draw (for "visible" and panning).
    pub map_px: (usize, usize),
}

impl<S: Store> App<S> {
    pub fn new(session: Session<S>, keymap: Keymap, title: String) -> Self {
        let mut app = App {
            session,
            keymap,
            view: View { centre: [0.0, 0.0], mpp: 0.1 },
            mode: Mode::Normal,
            height_shading: false,
            palette: Palette::TrueColor,
            backdrop: None,
            backdrop_note: None,
            rules: None,
            step: 2,
            snap: true,
            track_frame: true,
            message: None,
            quit: false,
            title,
            map_px: (120, 80),
        };
        app.centre_on_current();
        app
    }

    pub fn step_m(&self) -> f64 {
        STEPS[self.step]
    }

    pub fn current(&self) -> Option<&ReviewFeature> {
        self.session.current()
    }

    /// Centres the view on the selected feature, zoomed so it fills about half the map.
    pub fn centre_on_current(&mut self) {
        if let Some(f) = self.session.current() {
            let b = geom::bbox(&f.geometry);
            self.view.centre = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
            let (w, h) = (self.map_px.0.max(8) as f64, self.map_px.1.max(8) as f64);
            let need = ((b[2] - b[0]) / (w * 0.5)).max((b[3] - b[1]) / (h * 0.5));
            self.view.mpp = need.clamp(0.02, 2.0);
        } else if let Some(e) = self.backdrop.as_ref().and_then(|b| b.extent()) {
            self.view.centre = [(e[0] + e[2]) / 2.0, (e[1] + e[3]) / 2.0];
        }
    }

    /// Keeps the selected feature in view without re-zooming when it already fits.
    fn follow_current(&mut self) {
        let Some(f) = self.session.current() else { return };
        let b = geom::bbox(&f.geometry);
        let v = self.view.bbox(self.map_px.0, self.map_px.1);
        let fits = (b[2] - b[0]) < (v[2] - v[0]) * 0.8 && (b[3] - b[1]) < (v[3] - v[1]) * 0.8;
        if fits {
            self.view.centre = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
        } else {
            self.centre_on_current();
        }
    }

    fn say(&mut self, text: impl Into<String>) {
        self.message = Some((text.into(), false));
    }

    fn fail(&mut self, e: impl std::fmt::Display) {
        self.message = Some((e.to_string(), true));
    }

    fn done<T>(&mut self, r: Result<T>, ok: impl FnOnce(&mut Self, T)) {
        match r {
            Ok(v) => ok(self, v),
            Err(e) => self.fail(e),
        }
    }

    /// One key press.
    pub fn on_key(&mut self, key: Key) {
        // Text input takes printable keys before the keymap does.
        if let Mode::TextInput { input, .. } = &mut self.mode {
            match key.code {
                KeyCodeKey::Char(c) if !key.ctrl && !key.alt => {
                    input.push(c);
                    return;
                }
                KeyCodeKey::Backspace => {
                    input.pop();
                    return;
                }
                _ => {}
            }
        }
        // In menus, digits choose an entry directly.
        if let KeyCodeKey::Char(d @ '1'..='9') = key.code
            && matches!(
                self.mode,
                Mode::Relabel { .. }
                    | Mode::Layers { .. }
                    | Mode::AddClass { .. }
                    | Mode::Attributes { .. }
                    | Mode::AttributeValue { .. }
            )
        {
            let n = d as usize - '1' as usize;
            self.menu_choose(n);
            return;
        }
        if let Mode::Prompt { pending, .. } = &self.mode {
            let pending = pending.clone();
            match key.code {
                KeyCodeKey::Char('y') | KeyCodeKey::Enter => {
                    self.mode = Mode::Normal;
                    self.run_pending(pending);
                }
                _ => {
                    self.mode = Mode::Normal;
                    self.say("cancelled");
                }
            }
            return;
        }
        match self.keymap.action(&key) {
            Some(a) => self.on_action(a),
            None => {
                if self.mode == Mode::Help {
                    self.mode = Mode::Normal;
                } else {
                    self.message = Some((format!("{} does nothing here (? for help)", key.label()), true));
                }
            }
        }
    }

    pub fn on_action(&mut self, a: Action) {
        if a != Action::Help {
            self.message = None;
        }
        match self.mode.clone() {
            Mode::Normal => self.normal(a),
            Mode::Help => {
                if matches!(a, Action::Quit) {
                    self.quit = true;
                }
                self.mode = Mode::Normal;
            }
            Mode::Relabel { selected } => self.menu(a, selected, self.session.classes().len()),
            Mode::Attributes { selected } => self.menu(a, selected, ATTRIBUTES.len()),
            Mode::AttributeValue { attribute, selected } => {
                self.menu(a, selected, ATTRIBUTES[attribute].1.map_or(0, |v| v.len()) + 1)
            }
            Mode::Layers { selected } => self.menu(a, selected, self.session.layers().len()),
            Mode::AddClass { selected, .. } => self.menu(a, selected, self.session.classes().len()),
            Mode::TextInput { purpose, input } => match a {
                Action::Accept => {
                    self.mode = Mode::Normal;
                    self.text_done(purpose, input);
                }
                Action::Cancel => self.mode = Mode::Normal,
                _ => {}
            },
            Mode::Move { vertex, offset } => self.move_mode(a, vertex, offset),
            Mode::Extend { at_end, distance } => self.extend_mode(a, at_end, distance),
            Mode::Draw { cursor, first } => self.draw_mode(a, cursor, first),
            Mode::Prompt { .. } => {}
        }
    }

    fn pan(&mut self, dx: f64, dy: f64) {
        let (w, h) = self.map_px;
        self.view.centre[0] += dx * w as f64 * self.view.mpp / 4.0;
        self.view.centre[1] += dy * h as f64 * self.view.mpp / 4.0;
    }

    fn zoom(&mut self, factor: f64) {
        self.view.mpp = (self.view.mpp * factor).clamp(0.005, 50.0);
    }

    fn normal(&mut self, a: Action) {
        let id = self.current().map(|f| f.id);
        match a {
            Action::Next => {
                let r = self.session.next_in_queue();
                self.done(r, |s, _| s.follow_current());
            }
            Action::Prev => {
                let r = self.session.prev_in_queue();
                self.done(r, |s, _| s.follow_current());
            }
            Action::NextUnreviewed => {
                let r = self.session.next_unreviewed();
                self.done(r, |s, found| {
                    if found {
                        s.follow_current();
                    } else {
                        s.say("every feature in the queue has been reviewed");
                    }
                });
            }
            Action::Quit => self.quit = true,
            Action::Help => self.mode = Mode::Help,
            Action::Undo => {
                let r = self.session.undo();
                self.done(r, |s, what| match what {
                    Some(w) => s.say(format!("undid {w}")),
                    None => s.say("nothing to undo"),
                });
            }
            Action::Redo => {
                let r = self.session.redo();
                self.done(r, |s, what| match what {
                    Some(w) => s.say(format!("redid {w}")),
                    None => s.say("nothing to redo"),
                });
            }
            Action::Jump => self.mode = Mode::TextInput { purpose: TextPurpose::Jump, input: String::new() },
            Action::Layers => self.mode = Mode::Layers { selected: 0 },
            Action::Shading => self.height_shading = !self.height_shading,
            Action::Centre => self.centre_on_current(),
            Action::ZoomIn => self.zoom(1.0 / 1.5),
            Action::ZoomOut => self.zoom(1.5),
            Action::Up => self.pan(0.0, 1.0),
            Action::Down => self.pan(0.0, -1.0),
            Action::Left => self.pan(-1.0, 0.0),
            Action::Right => self.pan(1.0, 0.0),
            Action::StepUp => self.step = (self.step + 1).min(STEPS.len() - 1),
            Action::StepDown => self.step = self.step.saturating_sub(1),
            Action::ToggleSnap => self.snap = !self.snap,
            Action::ToggleFrame => self.track_frame = !self.track_frame,
            Action::Add => {
                self.mode = Mode::Draw { cursor: self.view.centre, first: None };
            }
            Action::Cancel | Action::Accept | Action::SwitchEnd => {}
            _ => {
                let Some(id) = id else {
                    self.fail("no feature selected (the queue is empty)");
                    return;
                };
                self.feature_action(a, id);
            }
        }
    }

    fn feature_action(&mut self, a: Action, id: i64) {
        match a {
            Action::Confirm => {
                let r = self.session.confirm(id);
                self.done(r, |s, _| {
                    s.say(format!("confirmed {id}"));
                    let _ = s.session.next_in_queue();
                    s.follow_current();
                });
            }
            Action::ConfirmVisible => {
                let layer = self.current().map(|f| f.layer.clone()).unwrap_or_default();
                let ids = self.session.visible_candidates(&layer, self.view.bbox(self.map_px.0, self.map_px.1));
                let r = self.session.confirm_all(&ids);
                self.done(r, |s, n| s.say(format!("confirmed {n} {layer} in view")));
            }
            Action::Reject => {
                let r = self.session.reject(id);
                self.done(r, |s, _| {
                    s.say(format!("rejected {id}"));
                    let _ = s.session.next_in_queue();
                    s.follow_current();
                });
            }
            Action::Relabel => {
                let cur = self.current().map(|f| f.class.clone()).unwrap_or_default();
                let selected = self.session.classes().iter().position(|c| c.class == cur).unwrap_or(0);
                self.mode = Mode::Relabel { selected };
            }
            Action::EditAttributes => self.mode = Mode::Attributes { selected: 0 },
            Action::Move => self.mode = Mode::Move { vertex: None, offset: [0.0, 0.0] },
            Action::MoveVertex => self.mode = Mode::Move { vertex: Some(0), offset: [0.0, 0.0] },
            Action::Extend => {
                if matches!(self.current().map(|f| &f.geometry), Some(Geometry::LineString(_))) {
                    self.mode = Mode::Extend { at_end: true, distance: 0.0 };
                } else {
                    self.fail("only lines extend (re-label first?)");
                }
            }
            Action::Split => {
                let r = self.session.split(id, None);
                self.done(r, |s, new| s.say(format!("split {id}: the second half is {new}")));
            }
            Action::Delete => {
                self.mode =
                    Mode::Prompt { question: format!("delete feature {id}? (y/n)"), pending: Pending::Delete(id) }
            }
            Action::Merge => match self.merge_partner(id) {
                Some((other, gap)) => {
                    self.mode = Mode::Prompt {
                        question: format!("merge {id} with {other} ({gap:.2} m apart)? (y/n)"),
                        pending: Pending::Merge(id, other),
                    }
                }
                None => self.fail("no other live feature of the same class within 30 m to merge with"),
            },
            _ => {}
        }
    }

    /// The nearest live feature of the same class (end to end for lines), within 30 m.
    fn merge_partner(&self, id: i64) -> Option<(i64, f64)> {
        let f = self.session.feature(id)?;
        let ends: Vec<[f64; 3]> = match &f.geometry {
            Geometry::LineString(l) => vec![l[0], l[l.len() - 1]],
            g => vec![{
                let c = geom::centroid(g);
                [c[0], c[1], 0.0]
            }],
        };
        self.session
            .features()
            .iter()
            .filter(|o| o.id != id && o.class == f.class && o.status != Status::Deleted && o.status != Status::Rejected)
            .map(|o| {
                let d = ends.iter().map(|e| geom::distance(&o.geometry, e[0], e[1])).fold(f64::INFINITY, f64::min);
                (o.id, d)
            })
            .filter(|(_, d)| *d <= 30.0)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
    }

    fn run_pending(&mut self, p: Pending) {
        match p {
            Pending::Merge(a, b) => {
                let r = self.session.merge(a, b);
                self.done(r, |s, _| s.say(format!("merged {b} into {a}")));
            }
            Pending::Delete(id) => {
                let r = self.session.delete(id);
                self.done(r, |s, _| s.say(format!("deleted {id}")));
            }
        }
    }

    fn menu(&mut self, a: Action, selected: usize, len: usize) {
        let set = |m: &mut Mode, v: usize| match m {
            Mode::Relabel { selected }
            | Mode::Attributes { selected }
            | Mode::AttributeValue { selected, .. }
            | Mode::Layers { selected }
            | Mode::AddClass { selected, .. } => *selected = v,
            _ => {}
        };
        match a {
            Action::Up => set(&mut self.mode, selected.saturating_sub(1)),
            Action::Down => set(&mut self.mode, (selected + 1).min(len.saturating_sub(1))),
            Action::Accept | Action::Right => self.menu_choose(selected),
            Action::Cancel | Action::Quit | Action::Left => self.mode = Mode::Normal,
            _ => {}
        }
    }

    fn menu_choose(&mut self, n: usize) {
        let id = self.current().map(|f| f.id);
        match self.mode.clone() {
            Mode::Relabel { .. } => {
                self.mode = Mode::Normal;
                let (Some(id), Some(c)) = (id, self.session.classes().get(n).map(|c| c.class.clone())) else { return };
                let r = self.session.relabel(id, &c);
                self.done(r, |s, _| s.say(format!("{id} is now a {c}")));
            }
            Mode::Attributes { .. } if n < ATTRIBUTES.len() => {
                self.mode = match ATTRIBUTES[n].1 {
                    Some(_) => Mode::AttributeValue { attribute: n, selected: 0 },
                    None => Mode::TextInput { purpose: TextPurpose::Attribute(n), input: String::new() },
                };
            }
            Mode::AttributeValue { attribute, .. } => {
                self.mode = Mode::Normal;
                let Some(id) = id else { return };
                let (name, values) = ATTRIBUTES[attribute];
                let values = values.unwrap_or(&[]);
                let value = values.get(n).copied();
                if n > values.len() {
                    return;
                }
                let r = self.session.set_attribute(id, name, value);
                self.done(r, |s, _| s.say(format!("{id}: {name} = {}", value.unwrap_or("(unset)"))));
            }
            Mode::Layers { .. } => {
                if let Some((layer, ..)) = self.session.layers().get(n).cloned() {
                    let r = self.session.toggle_layer(&layer);
                    self.done(r, |s, _| s.mode = Mode::Layers { selected: n });
                }
            }
            Mode::AddClass { geometry, .. } => {
                self.mode = Mode::Normal;
                let Some(c) = self.session.classes().get(n).map(|c| c.class.clone()) else { return };
                let r = self.session.add(&c, geometry);
                self.done(r, |s, new| {
                    s.say(format!("added {c} {new}"));
                    let _ = s.session.jump(new);
                });
            }
            _ => {}
        }
    }

    fn text_done(&mut self, purpose: TextPurpose, input: String) {
        match purpose {
            TextPurpose::Jump => match input.trim().parse::<i64>() {
                Ok(id) => {
                    let r = self.session.jump(id);
                    self.done(r, |s, _| s.centre_on_current());
                }
                Err(_) => self.fail(format!("`{input}` is not a feature id")),
            },
            TextPurpose::Attribute(n) => {
                let Some(id) = self.current().map(|f| f.id) else { return };
                let name = ATTRIBUTES[n].0;
                let v = input.trim();
                let r = self.session.set_attribute(id, name, if v.is_empty() { None } else { Some(v) });
                self.done(r, |s, _| s.say(format!("{id}: {name} = {}", if v.is_empty() { "(unset)" } else { v })));
            }
        }
    }

    /// The displacement of a pending move as a `Move` in the chosen frame.
    fn pending_move(&self, offset: [f64; 2]) -> Move {
        if self.track_frame && self.session.trajectory().is_some() {
            Move::Track { along: offset[0], across: offset[1] }
        } else {
            Move::Grid { dx: offset[0], dy: offset[1] }
        }
    }

    /// The grid shift of `offset` at the selected feature (for the preview).
    fn preview_shift(&self, offset: [f64; 2]) -> [f64; 2] {
        match self.pending_move(offset) {
            Move::Grid { dx, dy } => [dx, dy],
            Move::Track { along, across } => {
                let c = self.current().map(|f| geom::centroid(&f.geometry)).unwrap_or(self.view.centre);
                match self.session.track_direction(c[0], c[1]) {
                    Some(u) => [along * u[0] - across * u[1], along * u[1] + across * u[0]],
                    None => [along, across],
                }
            }
        }
    }

    /// The geometry the current mode would commit, for drawing.
    pub fn preview(&self) -> Option<Geometry> {
        let f = self.current()?;
        match &self.mode {
            Mode::Move { vertex, offset } => {
                let d = self.preview_shift(*offset);
                Some(match vertex {
                    None => geom::translate(&f.geometry, d[0], d[1]),
                    Some(i) => {
                        let v = geom::vertex(&f.geometry, *i)?;
                        geom::set_vertex(&f.geometry, *i, [v[0] + d[0], v[1] + d[1]])
                    }
                })
            }
            Mode::Extend { at_end, distance } => geom::extend(&f.geometry, *at_end, *distance),
            Mode::Draw { cursor, first: Some(a) } => Some(self.drawn_box(*a, *cursor, 0.0)),
            _ => None,
        }
    }

    /// The box drawn from corner `a` to `b`: square to the trajectory at `a` in the lane-aligned
    /// frame (markings are laid out along and across the road), else north-up.
    fn drawn_box(&self, a: [f64; 2], b: [f64; 2], z: f64) -> Geometry {
        match self.session.track_direction(a[0], a[1]).filter(|_| self.track_frame) {
            Some(u) => geom::oriented_rectangle(a, b, u, z),
            None => geom::rectangle(a, b, z),
        }
    }

    fn move_mode(&mut self, a: Action, vertex: Option<usize>, mut offset: [f64; 2]) {
        let s = self.step_m();
        // In the track frame, up = ahead along the trajectory, left = to its left.
        match a {
            Action::Up => offset[if self.track_frame { 0 } else { 1 }] += s,
            Action::Down => offset[if self.track_frame { 0 } else { 1 }] -= s,
            Action::Left => {
                if self.track_frame {
                    offset[1] += s
                } else {
                    offset[0] -= s
                }
            }
            Action::Right => {
                if self.track_frame {
                    offset[1] -= s
                } else {
                    offset[0] += s
                }
            }
            Action::StepUp => self.step = (self.step + 1).min(STEPS.len() - 1),
            Action::StepDown => self.step = self.step.saturating_sub(1),
            Action::ToggleSnap => self.snap = !self.snap,
            Action::ToggleFrame => {
                self.track_frame = !self.track_frame;
                offset = [0.0, 0.0];
            }
            Action::ZoomIn => self.zoom(1.0 / 1.5),
            Action::ZoomOut => self.zoom(1.5),
            Action::SwitchEnd => {
                if let (Some(i), Some(f)) = (vertex, self.current()) {
                    let n = geom::vertex_count(&f.geometry).max(1);
                    self.mode = Mode::Move { vertex: Some((i + 1) % n), offset: [0.0, 0.0] };
                }
                return;
            }
            Action::Cancel => {
                self.mode = Mode::Normal;
                self.say("move cancelled");
                return;
            }
            Action::Accept => {
                self.mode = Mode::Normal;
                let Some(id) = self.current().map(|f| f.id) else { return };
                let mv = self.pending_move(offset);
                let r = match vertex {
                    None => self.session.translate(id, mv, self.snap),
                    Some(i) => self.session.move_vertex(id, i, mv, self.snap),
                };
                let snapped = if self.snap && self.session.has_snap_index() { " (snapped)" } else { "" };
                self.done(r, |s, _| s.say(format!("moved {id}{snapped}")));
                return;
            }
            _ => return,
        }
        if matches!(self.mode, Mode::Move { .. }) {
            self.mode = Mode::Move { vertex, offset };
        }
    }

    fn extend_mode(&mut self, a: Action, at_end: bool, mut distance: f64) {
        let s = self.step_m();
        match a {
            Action::Up | Action::Right => distance += s,
            Action::Down | Action::Left => distance = (distance - s).max(0.0),
            Action::StepUp => self.step = (self.step + 1).min(STEPS.len() - 1),
            Action::StepDown => self.step = self.step.saturating_sub(1),
            Action::ToggleSnap => self.snap = !self.snap,
            Action::SwitchEnd => {
                self.mode = Mode::Extend { at_end: !at_end, distance };
                return;
            }
            Action::Cancel => {
                self.mode = Mode::Normal;
                return;
            }
            Action::Accept => {
                self.mode = Mode::Normal;
                let Some(id) = self.current().map(|f| f.id) else { return };
                if distance <= 0.0 {
                    self.say("nothing to extend");
                    return;
                }
                let r = self.session.extend(id, at_end, distance, self.snap);
                self.done(r, |s, _| s.say(format!("extended {id} by {distance:.2} m")));
                return;
            }
            _ => return,
        }
        self.mode = Mode::Extend { at_end, distance };
    }

    fn draw_mode(&mut self, a: Action, mut cursor: [f64; 2], first: Option<[f64; 2]>) {
        // One pixel at this zoom, but at least the move step, so drawing is fine but not slow.
        let s = self.view.mpp.max(self.step_m());
        match a {
            Action::Up => cursor[1] += s,
            Action::Down => cursor[1] -= s,
            Action::Left => cursor[0] -= s,
            Action::Right => cursor[0] += s,
            Action::ZoomIn => self.zoom(1.0 / 1.5),
            Action::ZoomOut => self.zoom(1.5),
            Action::StepUp => self.step = (self.step + 1).min(STEPS.len() - 1),
            Action::StepDown => self.step = self.step.saturating_sub(1),
            Action::Cancel => {
                self.mode = Mode::Normal;
                return;
            }
            Action::Accept => match first {
                None => {
                    self.mode = Mode::Draw { cursor, first: Some(cursor) };
                    self.say("first corner set: move to the opposite corner, Enter");
                    return;
                }
                Some(a) => {
                    if (a[0] - cursor[0]).abs() < 1e-6 || (a[1] - cursor[1]).abs() < 1e-6 {
                        self.fail("the box has no area: move the cursor first");
                        return;
                    }
                    let z = self.current().and_then(|f| f.geometry.points().first().map(|p| p[2])).unwrap_or(0.0);
                    self.mode = Mode::AddClass { geometry: self.drawn_box(a, cursor, z), selected: 0 };
                    return;
                }
            },
            _ => return,
        }
        // Keep the cursor on screen.
        let b = self.view.bbox(self.map_px.0, self.map_px.1);
        if cursor[0] < b[0] || cursor[0] > b[2] || cursor[1] < b[1] || cursor[1] > b[3] {
            self.view.centre = cursor;
        }
        self.mode = Mode::Draw { cursor, first };
    }

    /// The keys valid in the current mode, for the command bar: (key, what).
    pub fn command_bar(&self) -> Vec<(String, &'static str)> {
        let k = |a: Action| self.keymap.key_label(a);
        let list: Vec<(Action, &'static str)> = match &self.mode {
            Mode::Normal => {
                let mut v = vec![
                    (Action::Next, "next"),
                    (Action::Prev, "prev"),
                    (Action::Confirm, "confirm"),
                    (Action::Reject, "reject"),
                    (Action::Relabel, "re-label"),
                    (Action::Move, "move"),
                    (Action::EditAttributes, "attrs"),
                ];
                if self.session.can_undo() {
                    v.push((Action::Undo, "undo"));
                }
                if self.session.can_redo() {
                    v.push((Action::Redo, "redo"));
                }
                v.extend([(Action::Help, "help"), (Action::Quit, "quit")]);
                v
            }
            Mode::Help => vec![(Action::Cancel, "close")],
            Mode::Relabel { .. } | Mode::Attributes { .. } | Mode::AttributeValue { .. } | Mode::AddClass { .. } => {
                vec![(Action::Up, "up"), (Action::Down, "down"), (Action::Accept, "choose"), (Action::Cancel, "cancel")]
            }
            Mode::Layers { .. } => {
                vec![
                    (Action::Up, "up"),
                    (Action::Down, "down"),
                    (Action::Accept, "show/hide"),
                    (Action::Cancel, "close"),
                ]
            }
            Mode::TextInput { .. } => vec![(Action::Accept, "ok"), (Action::Cancel, "cancel")],
            Mode::Move { vertex, .. } => {
                let mut v = vec![
                    (Action::Up, "move"),
                    (Action::StepUp, "step+"),
                    (Action::StepDown, "step-"),
                    (Action::ToggleSnap, "snap"),
                    (Action::ToggleFrame, "frame"),
                ];
                if vertex.is_some() {
                    v.push((Action::SwitchEnd, "next vertex"));
                }
                v.extend([(Action::Accept, "commit"), (Action::Cancel, "cancel")]);
                v
            }
            Mode::Extend { .. } => vec![
                (Action::Up, "longer"),
                (Action::Down, "shorter"),
                (Action::SwitchEnd, "other end"),
                (Action::ToggleSnap, "snap"),
                (Action::Accept, "commit"),
                (Action::Cancel, "cancel"),
            ],
            Mode::Draw { first, .. } => vec![
                (Action::Up, "cursor"),
                (Action::Accept, if first.is_some() { "second corner" } else { "first corner" }),
                (Action::Cancel, "cancel"),
            ],
            Mode::Prompt { .. } => return vec![("y".into(), "yes"), ("n".into(), "no")],
        };
        list.into_iter()
            .map(|(a, what)| {
                let label = if a == Action::Up && matches!(self.mode, Mode::Move { .. } | Mode::Draw { .. }) {
                    "arrows".to_string()
                } else {
                    k(a)
                };
                (label, what)
            })
            .collect()
    }
}
