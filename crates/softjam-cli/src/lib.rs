//! Shared pieces of the softjam binaries: argument overrides, progress, benchmarks.

pub mod alloc;
pub mod analyze;
pub mod analyze_bench;
pub mod bench;
pub mod bench_aging;
pub mod pipeline;
pub mod progress;
pub mod recording;
pub mod report;
pub mod simulate;
pub mod slurm;
pub mod viewer;
