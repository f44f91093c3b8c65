//! Review: the operator's engine over a project — queue, actions, undo/redo, snapping,
//! persistence through a `Store`. No terminal here; `tui` is a thin layer over it.
pub mod geom;
pub mod memory;
pub mod model;
pub mod session;
pub mod snap;

pub use memory::MemoryStore;
pub use model::{Change, LogEntry, ReviewFeature, Status, Store, StoredTrajectory};
pub use session::{ClassDef, Move, Session};
pub use snap::{SnapIndex, SnapOptions};
