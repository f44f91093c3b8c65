//! The `scene` layer (to be implemented).
