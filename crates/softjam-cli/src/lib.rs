//! Shared pieces of the softjam binaries: argument overrides, progress, benchmarks.

pub mod alloc;
pub mod bench;
pub mod progress;
pub mod recording;
pub mod simulate;
