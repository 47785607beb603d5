//! Reading a recording back: the file is memory-mapped and streamed chunk by chunk, so memory
//! stays bounded by one decompressed chunk and one decoded frame. A truncated file (a killed
//! run) yields everything up to its last complete chunk, then a [`ReplayError::Truncated`].

use crate::records::{ChunkBuf, Data, Item, Records};
use crate::topics;
use prost::Message;
use softjam_core::{Checkpoint, Diagnostics, Frame, RunHeader};
use softjam_schema::header::header_from_wire;
use softjam_schema::{convert, wire, WireError};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod file;
mod stats;
use file::*;
pub use stats::{Stats, TopicStats};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP recording: {reason}")]
    NotMcap { path: String, reason: String },
    #[error("{path} has no softjam run header (topic /header): {reason}")]
    NoHeader { path: String, reason: String },
    #[error("{path} is truncated or corrupt after {messages} readable messages (last readable t = {last_t}): {reason}")]
    Truncated {
        path: String,
        messages: u64,
        last_t: f64,
        reason: String,
    },
    #[error("{path}: a {topic} message (log_time {log_time}) does not decode: {reason}")]
    Decode {
        path: String,
        topic: String,
        log_time: u64,
        reason: String,
    },
    #[error("{path}: {source}")]
    Wire { path: String, source: WireError },
    #[error("{path} records d = {found}, but d = {expected} was asked for")]
    Dimension {
        path: String,
        expected: usize,
        found: u32,
    },
    #[error("{path}: its header's `{field}` = {value} {allowed} (a corrupt header)")]
    BadHeader {
        path: String,
        field: &'static str,
        value: String,
        allowed: String,
    },
    #[error("{path} has no messages on {topic}{hint}")]
    MissingTopic {
        path: String,
        topic: String,
        hint: String,
    },
}

/// One raw message of the recording, in file (= time) order.
#[derive(Clone, Debug)]
pub struct Sample {
    pub topic: String,
    pub log_time: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// One message's bytes, borrowed from the mapped file or its decompressed chunk.
pub struct RawMessage<'a> {
    pub log_time: u64,
    data: Data<'a>,
}

impl RawMessage<'_> {
    /// The decompressed chunk that holds these bytes, shared: a reader that hands out views
    /// of the message keeps it alive with this. `None` for bytes that lie in the file itself
    /// (an uncompressed chunk), which live as long as the [`Replay`].
    pub fn chunk(&self) -> Option<Arc<ChunkBuf>> {
        match &self.data {
            Data::Chunk(c, _) => Some(c.clone()),
            Data::File(_) => None,
        }
    }
}

impl std::ops::Deref for RawMessage<'_> {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.data
    }
}

/// Chunks decompressed ahead of the reader, on threads of their own: none for the typed
/// readers, whose callers (the analyses) spend far longer on a frame than its decompression
/// and would hold each extra chunk's buffer in memory for little (one ahead cost `fields`
/// 58 MB of peak RSS on an N = 10⁶ recording and saved 4 % of its time), and two for
/// [`Replay::frame_messages`], whose callers (the Python package) do little with a frame, so
/// that both cores decompress (~34 MB, ~40 ms a frame at N = 10⁶ in d = 2).
const READ_AHEAD: usize = 0;
const READ_AHEAD_FRAMES: usize = 2;

/// An open recording.
pub struct Replay {
    path: PathBuf,
    map: Arc<Bytes>,
    header: RunHeader,
    finished: bool,
}

impl Replay {
    pub fn open(path: &Path) -> Result<Self, ReplayError> {
        Self::from_source(path, Bytes::Map(map_file(path)?))
    }

    /// A recording held in memory; `name` stands for its path in messages.
    pub fn from_bytes(bytes: Vec<u8>, name: &str) -> Result<Self, ReplayError> {
        Self::from_source(Path::new(name), Bytes::Owned(bytes))
    }

    fn from_source(path: &Path, map: Bytes) -> Result<Self, ReplayError> {
        let p = path.display().to_string();
        if map.len() < 8 || &map[..8] != mcap::MAGIC {
            return Err(ReplayError::NotMcap {
                path: p,
                reason: "it does not start with the MCAP magic bytes".into(),
            });
        }
        let finished = has_summary(&map);
        let mut r = Self {
            path: path.to_path_buf(),
            map: Arc::new(map),
            header: RunHeader::default(),
            finished,
        };
        let first = r
            .samples()?
            .find(|s| s.as_ref().map_or(true, |s| s.topic == topics::HEADER));
        let h = match first {
            Some(Ok(s)) => wire::RunHeader::decode(s.data.as_slice())
                .map(header_from_wire)
                .map_err(|e| r.decode_err(topics::HEADER, s.log_time, e))?,
            None => {
                return Err(ReplayError::NoHeader {
                    path: p,
                    reason: "not a softjam recording, or cut before its first chunk".into(),
                })
            }
            Some(Err(ReplayError::Truncated { reason, .. })) => {
                return Err(ReplayError::NoHeader {
                    path: p,
                    reason: format!("the file is cut or corrupt before it: {reason}"),
                })
            }
            Some(Err(e)) => return Err(e),
        };
        check_header(&h, &p)?;
        r.header = h;
        Ok(r)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn header(&self) -> &RunHeader {
        &self.header
    }

    pub fn dim(&self) -> usize {
        self.header.dim as usize
    }

    /// True when the file ends with a summary section and the closing magic bytes.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    pub fn file_bytes(&self) -> u64 {
        self.map.len() as u64
    }

    fn decode_err(&self, topic: &str, log_time: u64, e: prost::DecodeError) -> ReplayError {
        ReplayError::Decode {
            path: self.path.display().to_string(),
            topic: topic.into(),
            log_time,
            reason: e.to_string(),
        }
    }

    /// Messages of the topics `keep` accepts, in file order, borrowed from the mapped (or
    /// decompressed) bytes; each channel's topic is looked up once. The last item is a
    /// [`ReplayError::Truncated`] if the file is cut short.
    fn raw<'a>(
        &'a self,
        keep: impl Fn(&str) -> bool + 'a,
        ahead: usize,
    ) -> impl Iterator<Item = Result<(Arc<str>, mcap::records::MessageHeader, Data<'a>), ReplayError>> + 'a
    {
        let p = self.path.display().to_string();
        let source: crate::records::Source = self.map.clone();
        let mut records = Records::new(
            &self.map,
            Box::new(|at, len| self.map.release(at, len)),
            Some((source, ahead)),
        );
        let mut topics: HashMap<u16, Option<Arc<str>>> = HashMap::new();
        let (mut done, mut count, mut last_t) = (false, 0u64, f64::NAN);
        std::iter::from_fn(move || loop {
            if done {
                return None;
            }
            let item = match records.next() {
                None => {
                    done = true;
                    return None;
                }
                Some(Err(reason)) => {
                    done = true;
                    return Some(Err(ReplayError::Truncated {
                        path: p.clone(),
                        messages: count,
                        last_t,
                        reason,
                    }));
                }
                Some(Ok(item)) => item,
            };
            match item {
                Item::Channel { id, topic } => {
                    let topic = Some(Arc::<str>::from(topic)).filter(|t| keep(t));
                    topics.insert(id, topic);
                }
                Item::Message { header, data } => {
                    count += 1;
                    last_t = header.log_time as f64 * 1e-9;
                    match topics.get(&header.channel_id) {
                        Some(Some(t)) => return Some(Ok((t.clone(), header, data))),
                        Some(None) => {}
                        None => {
                            done = true;
                            return Some(Err(ReplayError::Truncated {
                                path: p.clone(),
                                messages: count - 1,
                                last_t,
                                reason: format!(
                                    "a message on channel {} comes before any channel record with that id (corrupt data)",
                                    header.channel_id
                                ),
                            }));
                        }
                    }
                }
            }
        })
    }

    /// Every message in file order; the last item is an error if the file is cut short.
    pub fn samples(
        &self,
    ) -> Result<impl Iterator<Item = Result<Sample, ReplayError>> + '_, ReplayError> {
        Ok(self.raw(|_| true, READ_AHEAD).map(|m| {
            m.map(|(topic, h, data)| Sample {
                topic: topic.to_string(),
                log_time: h.log_time,
                sequence: h.sequence,
                data: data.to_vec(),
            })
        }))
    }

    /// Messages of one topic, decoded straight from the mapped (or decompressed) bytes, without
    /// copying other topics' messages; the last item is an error if the file is cut short.
    pub fn topic<'a, T: Message + Default + 'a>(
        &'a self,
        topic: &'a str,
    ) -> Result<impl Iterator<Item = Result<T, ReplayError>> + 'a, ReplayError> {
        Ok(self.raw(move |t| t == topic, READ_AHEAD).map(move |m| {
            let (_, h, data) = m?;
            T::decode(&*data).map_err(|e| self.decode_err(topic, h.log_time, e))
        }))
    }

    fn check_dim<const D: usize>(&self) -> Result<(), ReplayError> {
        if self.dim() == D {
            Ok(())
        } else {
            Err(ReplayError::Dimension {
                path: self.path.display().to_string(),
                expected: D,
                found: self.header.dim,
            })
        }
    }

    /// Particle frames in time order, one decoded at a time.
    pub fn frames<const D: usize>(
        &self,
    ) -> Result<impl Iterator<Item = Result<Frame<D>, ReplayError>> + '_, ReplayError> {
        self.check_dim::<D>()?;
        Ok(self.raw(|t| t == topics::FRAMES, READ_AHEAD).map(move |m| {
            let (_, h, data) = m?;
            self.decode_frame::<D>(&data, h.log_time)
        }))
    }

    /// Tracer samples in time order.
    pub fn tracer_samples<const D: usize>(
        &self,
    ) -> Result<
        impl Iterator<Item = Result<softjam_core::TracerSample<D>, ReplayError>> + '_,
        ReplayError,
    > {
        self.check_dim::<D>()?;
        Ok(self
            .raw(|t| t == topics::TRACERS, READ_AHEAD)
            .map(move |m| {
                let (_, h, data) = m?;
                self.decode_tracers::<D>(&data, h.log_time)
            }))
    }

    /// The frame whose time is nearest t.
    pub fn frame_nearest<const D: usize>(&self, t: f64) -> Result<Frame<D>, ReplayError> {
        let m = self.frame_message_nearest(t)?;
        self.check_dim::<D>()?;
        self.decode_frame::<D>(&m.data, m.log_time)
    }

    /// The bytes of the /frames message whose time is nearest t.
    pub fn frame_message_nearest(&self, t: f64) -> Result<RawMessage<'_>, ReplayError> {
        let target = crate::log_time(t);
        // Only /frames messages are looked at, and the best one is kept, not copied.
        let mut best: Option<RawMessage<'_>> = None;
        for m in self.frame_messages() {
            let m = match m {
                Ok(m) => m,
                Err(ReplayError::Truncated { .. }) if best.is_some() => break,
                Err(e) => return Err(e),
            };
            if best
                .as_ref()
                .is_none_or(|b| m.log_time.abs_diff(target) < b.log_time.abs_diff(target))
            {
                best = Some(m);
            }
        }
        best.ok_or_else(|| self.missing(topics::FRAMES, " (the run's schedule recorded no frames)"))
    }

    /// The bytes of every /frames message in file order, for readers that decode the fields
    /// themselves (the Python package copies the packed arrays straight into its buffers);
    /// the last item is an error if the file is cut short.
    pub fn frame_messages(&self) -> impl Iterator<Item = Result<RawMessage<'_>, ReplayError>> + '_ {
        self.raw(|t| t == topics::FRAMES, READ_AHEAD_FRAMES)
            .map(|m| {
                m.map(|(_, h, data)| RawMessage {
                    log_time: h.log_time,
                    data,
                })
            })
    }

    /// One /frames message into a `Frame` (softjam_schema::fast_frame).
    fn decode_frame<const D: usize>(
        &self,
        data: &[u8],
        log_time: u64,
    ) -> Result<Frame<D>, ReplayError> {
        use softjam_schema::fast_frame::{frame_from_bytes, FrameError};
        frame_from_bytes::<D>(data, &self.header.radii).map_err(|e| match e {
            FrameError::Decode(e) => self.decode_err(topics::FRAMES, log_time, e),
            FrameError::Wire(source) => self.wire_err(source),
        })
    }

    /// One /tracers message into a `TracerSample`.
    fn decode_tracers<const D: usize>(
        &self,
        data: &[u8],
        log_time: u64,
    ) -> Result<softjam_core::TracerSample<D>, ReplayError> {
        let w = wire::TracerSample::decode(data)
            .map_err(|e| self.decode_err(topics::TRACERS, log_time, e))?;
        convert::tracers_from_wire::<D>(&w).map_err(|source| self.wire_err(source))
    }

    /// One /checkpoints message into a `Checkpoint`.
    fn decode_checkpoint<const D: usize>(
        &self,
        data: &[u8],
        log_time: u64,
    ) -> Result<Checkpoint<D>, ReplayError> {
        let w = wire::Checkpoint::decode(data)
            .map_err(|e| self.decode_err(topics::CHECKPOINTS, log_time, e))?;
        convert::checkpoint_from_wire::<D>(&w).map_err(|source| self.wire_err(source))
    }

    fn wire_err(&self, source: WireError) -> ReplayError {
        ReplayError::Wire {
            path: self.path.display().to_string(),
            source,
        }
    }

    /// All diagnostics rows. With `prefix_ok`, a truncated file gives its readable rows and the
    /// reason it ends; otherwise truncation is an error.
    pub fn diagnostics(
        &self,
        prefix_ok: bool,
    ) -> Result<(Vec<Diagnostics>, Option<String>), ReplayError> {
        let mut rows = Vec::new();
        for d in self.topic::<wire::Diagnostics>(topics::DIAGNOSTICS)? {
            match d {
                Ok(d) => rows.push(convert::diagnostics_from_wire(&d)),
                Err(e @ ReplayError::Truncated { .. }) if prefix_ok => {
                    return Ok((rows, Some(e.to_string())))
                }
                Err(e) => return Err(e),
            }
        }
        Ok((rows, None))
    }

    /// The diagnostics as a Polars frame, one row per recorded step (columns as in
    /// `schemas/softjam/v1/diagnostics.proto`), and the truncation reason when `prefix_ok`.
    #[cfg(feature = "polars")]
    pub fn diagnostics_frame(
        &self,
        prefix_ok: bool,
    ) -> Result<(polars::prelude::DataFrame, Option<String>), ReplayError> {
        use polars::prelude::{Column, DataFrame};
        let (rows, why) = self.diagnostics(prefix_ok)?;
        let f = |name: &str, g: fn(&Diagnostics) -> f64| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<f64>>())
        };
        let u = |name: &str, g: fn(&Diagnostics) -> u64| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<u64>>())
        };
        let u32s = |name: &str, g: fn(&Diagnostics) -> u32| {
            Column::new(name.into(), rows.iter().map(g).collect::<Vec<u32>>())
        };
        let cols = vec![
            u("step", |d| d.step),
            f("t", |d| d.t),
            f("dt", |d| d.dt),
            f("energy", |d| d.energy),
            f("v_rms", |d| d.v_rms),
            f("v_max", |d| d.v_max),
            f("dv_dt", |d| d.dv_dt),
            f("z", |d| d.z),
            u("rebuilds", |d| d.rebuilds),
            // The stabilized integrator's and the DPD drag's columns (NaN or 0 where a run
            // has no such thing), so that a recording read here has every column of its rows.
            u32s("stages", |d| d.stages),
            u("rejected", |d| d.rejected),
            f("error", |d| d.error),
            f("rho", |d| d.rho),
            f("power", |d| d.power),
            u32s("cg_iterations", |d| d.cg_iterations),
            f("cg_residual", |d| d.cg_residual),
        ];
        let df = DataFrame::new(rows.len(), cols).map_err(|e| ReplayError::Decode {
            path: self.path.display().to_string(),
            topic: topics::DIAGNOSTICS.into(),
            log_time: 0,
            reason: e.to_string(),
        })?;
        Ok((df, why))
    }

    /// The last checkpoint in the readable part of the file.
    pub fn last_checkpoint<const D: usize>(&self) -> Result<Option<Checkpoint<D>>, ReplayError> {
        self.check_dim::<D>()?;
        // Only /checkpoints messages are looked at, and the last one is kept, not copied.
        let mut last = None;
        for m in self.raw(|t| t == topics::CHECKPOINTS, READ_AHEAD) {
            match m {
                Ok((_, h, data)) => last = Some((h.log_time, data)),
                Err(ReplayError::Truncated { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        last.map(|(log_time, data)| self.decode_checkpoint::<D>(&data, log_time))
            .transpose()
    }

    pub fn missing(&self, topic: &str, hint: &str) -> ReplayError {
        ReplayError::MissingTopic {
            path: self.path.display().to_string(),
            topic: topic.into(),
            hint: hint.into(),
        }
    }
}
