//! tempo-adapters
