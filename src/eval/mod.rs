//! The `eval` layer (to be implemented).
