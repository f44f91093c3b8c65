//! Computes the registry's features for clusters (to be implemented).
