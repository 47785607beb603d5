//! MCAP recordings of softjam runs: the [`Recorder`] (writes off the simulation thread, closes a
//! chunk every few seconds, stops at its first I/O error) and [`Replay`] (reads a mapped file with
//! memory bounded by a chunk and a frame, and reads the readable prefix of a truncated one).

mod fail_stop;
pub mod recorder;
mod records;
pub mod replay;
pub mod topics;

pub use recorder::{Compression, RecordOptions, Recorder};
pub use records::ChunkBuf;
pub use replay::{RawMessage, Replay, ReplayError, Sample};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot write the recording {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("MCAP writer failed on {path}: {source}")]
    Mcap {
        path: String,
        source: mcap::McapError,
    },
    #[error("the recorder thread stopped after an earlier error: {0}")]
    Stopped(String),
    #[error("cannot compute the per-particle energies of the frame at step {step} (record.energies): {source}")]
    Energies {
        step: u64,
        source: softjam_core::NeighbourError,
    },
}

/// Everything a reader of a recording does, on bytes: open, stats, diagnostics, every frame,
/// tracer sample and checkpoint, the nearest frame, `verify`. Errors are expected on bad
/// input; what the replay fuzz target (`fuzz/`) and its regression tests run.
pub fn read_everything(bytes: Vec<u8>) -> Result<(), ReplayError> {
    fn read<const D: usize>(r: &Replay) {
        if let Ok(frames) = r.frames::<D>() {
            frames.for_each(drop);
        }
        if let Ok(tracers) = r.tracer_samples::<D>() {
            tracers.for_each(drop);
        }
        let _ = r.last_checkpoint::<D>();
        let _ = r.frame_nearest::<D>(1.0);
    }
    let r = Replay::from_bytes(bytes, "recording")?;
    let _ = r.stats();
    let _ = r.diagnostics(true);
    match r.dim() {
        2 => read::<2>(&r),
        _ => read::<3>(&r),
    }
    r.verify().map(drop)
}

/// log_time of a message at simulated time t: t × 10⁹, so viewers that read log_time as
/// nanoseconds show simulated time in seconds. The exact t is in every message as well.
pub fn log_time(t: f64) -> u64 {
    (t * 1e9).round().max(0.0) as u64
}
