//! The Path A pipeline: a processing profile's stage chain run over a survey, tile by tile
//! along the trajectory, with heavy stages cached on disk, and every output written from the
//! one candidate model.
pub mod autotrack;
pub mod cache;
pub mod profile;
pub mod report;
pub mod run;
pub mod source;
pub mod tiles;

pub use profile::Profile;
pub use run::{Plan, RulesIdentity, RunOutcome, RunRequest, plan, run};
