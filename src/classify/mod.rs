//! The `classify` layer (to be implemented).
