//! The `rules` layer (to be implemented).
