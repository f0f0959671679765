//! tempo-backends
