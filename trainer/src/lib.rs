//! wdrq trainer library.
