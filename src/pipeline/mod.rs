//! The `pipeline` layer (to be implemented).
