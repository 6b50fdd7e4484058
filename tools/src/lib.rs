//! Tools library.
