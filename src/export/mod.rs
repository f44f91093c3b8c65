//! The `export` layer (to be implemented).
