//! Cluster features: the one registry of feature names, units and docs shared by the pipeline
//! (which computes them) and the rule compiler (which checks rule files against them), and the
//! code that computes them from a cluster's points.
pub mod compute;
pub mod registry;

pub use registry::{Dim, FEATURES, FeatureDef, FeatureVector, N_FEATURES};
