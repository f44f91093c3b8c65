//! Review: the operator's engine over a project — queue, actions, undo/redo, snapping,
//! persistence through a `Store`. No terminal here; `tui` is a thin layer over it.
pub mod model;

pub use model::{Change, LogEntry, ReviewFeature, Status, Store, StoredTrajectory};
