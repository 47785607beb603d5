//! The MCAP writer. Messages are encoded and compressed on a thread of their own; the
//! simulation only hands over owned values through a bounded queue.

use crate::fail_stop::FailStop;
use crate::{log_time, topics, RecordError};
use mcap::records::{MessageHeader, Metadata};
use prost::Message;
use softjam_core::{
    Checkpoint, Diagnostics, Frame, Observer, ObserverError, RunHeader, TracerSample,
};
use softjam_schema::header::header_to_wire;
use softjam_schema::{convert, names, wire, FILE_DESCRIPTOR_SET};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    Zstd,
    Lz4,
    None,
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "zstd" => Ok(Self::Zstd),
            "lz4" => Ok(Self::Lz4),
            "none" => Ok(Self::None),
            _ => Err(format!(
                "compression `{s}`: allowed are `zstd`, `lz4`, `none`"
            )),
        }
    }
}

#[derive(Clone, Debug)]
pub struct RecordOptions {
    pub compression: Compression,
    /// Uncompressed bytes per chunk.
    pub chunk_size: u64,
    /// A chunk is closed at least this often (wall time), so a killed run loses at most this.
    pub flush_every: Duration,
    /// Velocities in frames as f32.
    pub f32_velocities: bool,
    /// Per-particle energies V_i in frames, computed on the recorder thread.
    pub energies: bool,
    /// Also write every frame as a `foxglove.PointCloud` on `/particles`, for other viewers.
    pub point_cloud: bool,
    /// Frames queued for the writer thread at most; the simulation waits beyond.
    pub frames_in_flight: usize,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            chunk_size: 4 << 20,
            flush_every: Duration::from_secs(2),
            f32_velocities: false,
            energies: false,
            point_cloud: false,
            frames_in_flight: 2,
        }
    }
}

/// What the writer thread reports when the file is finished.
#[derive(Clone, Debug, Default)]
pub struct RecordSummary {
    pub messages: u64,
    pub chunks: u32,
    pub bytes_on_disk: u64,
    /// Bytes of message data before compression.
    pub message_bytes: u64,
    pub frames: u64,
    /// Seconds the writer thread spent encoding, compressing and writing.
    pub busy_s: f64,
}

enum Job<const D: usize> {
    /// Consecutive rows, in order ([`Recorder::diagnostics`] sends them in batches).
    Diagnostics(Vec<Diagnostics>),
    Frame(Arc<Frame<D>>),
    Checkpoint(Box<Checkpoint<D>>),
    Tracers(wire::TracerSample),
    /// An already encoded message, copied from another recording (resume, recover).
    Raw {
        topic: String,
        log_time: u64,
        sequence: u32,
        data: Vec<u8>,
    },
}

type Throttle = Arc<(Mutex<usize>, Condvar)>;

/// Writes one recording. Dropping it without [`Recorder::finish`] still finishes the file.
pub struct Recorder<const D: usize> {
    tx: Option<SyncSender<Job<D>>>,
    handle: Option<JoinHandle<Result<RecordSummary, RecordError>>>,
    failed: Arc<Mutex<Option<String>>>,
    frames: Throttle,
    max_frames: usize,
    path: PathBuf,
    /// Diagnostics rows not yet sent, and when the first of them came.
    pending: Mutex<(Vec<Diagnostics>, Option<Instant>)>,
    /// How long a row may wait in `pending`.
    hold: Duration,
}

/// Diagnostics rows per message to the writer thread. One message per step woke that thread
/// at every step (5000 times a second at N = 2^14), taking a core from the two simulation
/// threads: `softjam-sim run` was 7-14 % slower than `bench` there
/// (bench/run_vs_bench.py). Rows wait at most a quarter of the flush interval, so what a
/// killed run loses is still bounded by that interval.
const DIAGNOSTICS_BATCH: usize = 64;

/// `dir/.name.PID.creating` (hidden, and unique to this process) when `path` is new or a
/// regular file; `None` for anything else that exists there.
fn staging_path(path: &Path) -> Option<PathBuf> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_file() => return None,
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return None,
        _ => {}
    }
    let name = path.file_name()?.to_string_lossy().into_owned();
    Some(path.with_file_name(format!(".{name}.{}.creating", std::process::id())))
}

type Writer = mcap::Writer<FailStop<BufWriter<File>>>;

/// The schemas, channels, metadata and header message, flushed to the file.
fn start(
    sink: FailStop<BufWriter<File>>,
    path: &Path,
    header: &RunHeader,
    opts: &RecordOptions,
) -> Result<(Writer, BTreeMap<String, u16>), RecordError> {
    let compression = match opts.compression {
        Compression::Zstd => Some(mcap::Compression::Zstd),
        Compression::Lz4 => Some(mcap::Compression::Lz4),
        Compression::None => None,
    };
    let p = path.display().to_string();
    let mcap_err = |source| RecordError::Mcap {
        path: p.clone(),
        source,
    };
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(opts.chunk_size))
        // Compress on the recorder thread alone: extra zstd workers would take cores from
        // the simulation.
        .compression_threads(0)
        // Level 1: positions are nearly incompressible, and higher levels only cost time.
        .compression_level(1)
        .library(format!("softjam {}", header.softjam_version))
        .create(sink)
        .map_err(mcap_err)?;
    let mut channels = BTreeMap::new();
    for (topic, schema) in [
        (topics::HEADER, names::HEADER),
        (topics::DIAGNOSTICS, names::DIAGNOSTICS),
        (topics::FRAMES, names::FRAME),
        (topics::TRACERS, names::TRACERS),
        (topics::CHECKPOINTS, names::CHECKPOINT),
    ] {
        let sid = w
            .add_schema(schema, "protobuf", FILE_DESCRIPTOR_SET)
            .map_err(mcap_err)?;
        let cid = w
            .add_channel(sid, topic, "protobuf", &BTreeMap::new())
            .map_err(mcap_err)?;
        channels.insert(topic.to_string(), cid);
    }
    if opts.point_cloud {
        let sid = w
            .add_schema(
                names::POINT_CLOUD,
                "protobuf",
                softjam_schema::FOXGLOVE_POINTCLOUD_FDS,
            )
            .map_err(mcap_err)?;
        let cid = w
            .add_channel(sid, topics::PARTICLES, "protobuf", &BTreeMap::new())
            .map_err(mcap_err)?;
        channels.insert(topics::PARTICLES.to_string(), cid);
    }
    w.write_metadata(&Metadata {
        name: topics::HEADER_METADATA.into(),
        metadata: header_metadata(header),
    })
    .map_err(mcap_err)?;
    let t0 = log_time(header.t_start);
    let hdr = MessageHeader {
        channel_id: channels[topics::HEADER],
        sequence: 0,
        log_time: t0,
        publish_time: t0,
    };
    w.write_to_known_channel(&hdr, &header_to_wire(header).encode_to_vec())
        .map_err(mcap_err)?;
    // The header in a chunk of its own, on disk before anything else: a recording is
    // identifiable (and resumable from its configuration) from the moment it exists, even
    // when the disk fills before the first frame's chunk closes.
    w.flush().map_err(mcap_err)?;
    Ok((w, channels))
}

impl<const D: usize> Recorder<D> {
    /// Creates the file and writes the schemas, channels, the header message and metadata.
    pub fn create(
        path: &Path,
        header: &RunHeader,
        opts: &RecordOptions,
    ) -> Result<Self, RecordError> {
        // Written under a hidden name and renamed once the header is on disk, so a file at
        // `path` always holds a run header: a run killed in its first milliseconds leaves
        // nothing to resume rather than an empty file that `resume` cannot read. Only for a
        // regular file: a device, a pipe or a symlink is written in place, never replaced.
        let staging = staging_path(path);
        let io_err = |source| RecordError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = File::create(staging.as_deref().unwrap_or(path)).map_err(io_err)?;
        let (sink, failed) = FailStop::new(BufWriter::with_capacity(1 << 20, file));
        let started = start(sink, path, header, opts).and_then(|x| match &staging {
            Some(s) => std::fs::rename(s, path).map_err(io_err).map(|()| x),
            None => Ok(x),
        });
        let (w, channels) = match started {
            Ok(x) => x,
            Err(e) => {
                if let Some(s) = &staging {
                    let _ = std::fs::remove_file(s);
                }
                return Err(e);
            }
        };
        let (tx, rx) = sync_channel(4096);
        let frames: Throttle = Arc::new((Mutex::new(0), Condvar::new()));
        let ctx = Thread {
            w: Some(w),
            channels,
            path: path.to_path_buf(),
            opts: opts.clone(),
            frames: frames.clone(),
            failed: failed.clone(),
        };
        let handle = std::thread::Builder::new()
            .name("softjam-recorder".into())
            .spawn(move || ctx.run(rx))
            .map_err(|source| RecordError::Io {
                path: path.display().to_string(),
                source,
            })?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            failed,
            frames,
            max_frames: opts.frames_in_flight.max(1),
            path: path.to_path_buf(),
            pending: Mutex::new((Vec::with_capacity(DIAGNOSTICS_BATCH), None)),
            hold: opts.flush_every / 4,
        })
    }

    /// Sends `job` after the diagnostics rows still pending, so the file keeps the order of
    /// the calls.
    fn send(&self, job: Job<D>) -> Result<(), RecordError> {
        self.send_pending()?;
        self.send_now(job)
    }

    fn send_pending(&self) -> Result<(), RecordError> {
        let rows = {
            let mut p = self.pending.lock().map_err(|_| self.stopped())?;
            if p.0.is_empty() {
                return Ok(());
            }
            p.1 = None;
            std::mem::replace(&mut p.0, Vec::with_capacity(DIAGNOSTICS_BATCH))
        };
        self.send_now(Job::Diagnostics(rows))
    }

    fn send_now(&self, job: Job<D>) -> Result<(), RecordError> {
        let tx = self
            .tx
            .as_ref()
            .ok_or_else(|| RecordError::Stopped("recorder already finished".into()))?;
        tx.send(job).map_err(|_| self.stopped())
    }

    fn stopped(&self) -> RecordError {
        let why = self
            .failed
            .lock()
            .ok()
            .and_then(|g| g.clone())
            .unwrap_or_else(|| "writer thread ended".into());
        // The file in the message: "No space left on device" alone does not say which disk.
        RecordError::Stopped(format!("writing {}: {why}", self.path.display()))
    }

    /// Queues one row of diagnostics; rows go to the writer in batches
    /// ([`DIAGNOSTICS_BATCH`], or after a quarter of the flush interval, or before any other
    /// message).
    pub fn diagnostics(&self, d: &Diagnostics) -> Result<(), RecordError> {
        let due = {
            let mut p = self.pending.lock().map_err(|_| self.stopped())?;
            p.0.push(*d);
            let since = *p.1.get_or_insert_with(Instant::now);
            p.0.len() >= DIAGNOSTICS_BATCH || since.elapsed() >= self.hold
        };
        if due {
            self.send_pending()?;
        }
        Ok(())
    }

    pub fn frame(&self, f: Frame<D>) -> Result<(), RecordError> {
        self.send_frame(Arc::new(f))
    }

    /// Waits while `frames_in_flight` frames are queued, so memory stays bounded.
    fn send_frame(&self, f: Arc<Frame<D>>) -> Result<(), RecordError> {
        let (lock, cv) = &*self.frames;
        let mut n = lock.lock().map_err(|_| self.stopped())?;
        while *n >= self.max_frames {
            let (g, _) = cv
                .wait_timeout(n, Duration::from_millis(50))
                .map_err(|_| self.stopped())?;
            n = g;
            if self.failed.lock().map(|g| g.is_some()).unwrap_or(true) {
                return Err(self.stopped());
            }
        }
        *n += 1;
        drop(n);
        self.send(Job::Frame(f))
    }

    pub fn checkpoint(&self, c: &Checkpoint<D>) -> Result<(), RecordError> {
        self.send(Job::Checkpoint(Box::new(c.clone())))
    }

    pub fn tracers(&self, s: &TracerSample<D>) -> Result<(), RecordError> {
        self.send(Job::Tracers(convert::tracers_to_wire(s)))
    }

    /// Copies an encoded message from another recording.
    pub fn raw(
        &self,
        topic: &str,
        log_time: u64,
        sequence: u32,
        data: Vec<u8>,
    ) -> Result<(), RecordError> {
        self.send(Job::Raw {
            topic: topic.to_string(),
            log_time,
            sequence,
            data,
        })
    }

    /// Writes the summary, chunk index and statistics and closes the file.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        let sent = self.send_pending();
        self.tx.take();
        match self.handle.take().map(|h| h.join()) {
            // The writer's own error says more than the failed send that followed it.
            Some(Ok(r)) => r.and_then(|s| sent.map(|()| s)),
            Some(Err(_)) => Err(RecordError::Stopped("recorder thread panicked".into())),
            None => Err(RecordError::Stopped("recorder already finished".into())),
        }
    }
}

impl<const D: usize> Drop for Recorder<D> {
    fn drop(&mut self) {
        let _ = self.send_pending();
        self.tx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl<const D: usize> Observer<D> for Recorder<D> {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        Ok(Recorder::diagnostics(self, d)?)
    }
    fn frame(&mut self, f: &Arc<Frame<D>>) -> Result<(), ObserverError> {
        Ok(Recorder::send_frame(self, f.clone())?)
    }
    fn checkpoint(&mut self, c: &Checkpoint<D>) -> Result<(), ObserverError> {
        Ok(Recorder::checkpoint(self, c)?)
    }
    fn tracers(&mut self, s: &TracerSample<D>) -> Result<(), ObserverError> {
        Ok(Recorder::tracers(self, s)?)
    }
}

fn header_metadata(h: &RunHeader) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("format_version".into(), h.format_version.to_string());
    m.insert("softjam_version".into(), h.softjam_version.clone());
    m.insert("git_commit".into(), h.git_commit.clone());
    m.insert("config_toml".into(), h.config_toml.clone());
    m.insert("seed".into(), h.seed.to_string());
    m.insert("dim".into(), h.dim.to_string());
    m.insert("n".into(), h.n.to_string());
    m.insert("box_side".into(), format!("{:e}", h.box_side));
    m.insert("phi".into(), format!("{:e}", h.phi));
    m.insert("position_convention".into(), h.position_convention.clone());
    m.insert("velocity_precision".into(), h.velocity_precision.clone());
    m.insert("log_time_convention".into(), h.log_time_convention.clone());
    m
}

struct Thread {
    w: Option<Writer>,
    channels: BTreeMap<String, u16>,
    path: PathBuf,
    opts: RecordOptions,
    frames: Throttle,
    failed: Arc<Mutex<Option<String>>>,
}

impl Thread {
    fn channel(&self, topic: &str) -> Result<u16, RecordError> {
        self.channels
            .get(topic)
            .copied()
            .ok_or_else(|| RecordError::Stopped(format!("unknown topic {topic}")))
    }

    fn run<const D: usize>(mut self, rx: Receiver<Job<D>>) -> Result<RecordSummary, RecordError> {
        let r = self.drain(rx);
        if let Err(e) = &r {
            // Make the simulation side see the failure at its next send.
            if let Ok(mut g) = self.failed.lock() {
                g.get_or_insert_with(|| e.to_string());
            }
            self.frames.1.notify_all();
        }
        r
    }

    fn drain<const D: usize>(
        &mut self,
        rx: Receiver<Job<D>>,
    ) -> Result<RecordSummary, RecordError> {
        let p = self.path.display().to_string();
        let mcap_err = |source| RecordError::Mcap {
            path: p.clone(),
            source,
        };
        let mut sum = RecordSummary::default();
        let mut last_flush = Instant::now();
        let mut w = self
            .w
            .take()
            .ok_or_else(|| RecordError::Stopped("writer missing".into()))?;
        let mut buf = Vec::new();
        loop {
            // Wake up now and then even without messages, to close chunks on time.
            let job = match rx.recv_timeout(self.opts.flush_every) {
                Ok(j) => Some(j),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            };
            if let Some(job) = job {
                let busy = Instant::now();
                buf.clear();
                // A batch of diagnostics rows is written here row by row; any other job is
                // one message (a frame two, with its point cloud), written after the match.
                let single = match &job {
                    Job::Diagnostics(rows) => {
                        let cid = self.channel(topics::DIAGNOSTICS)?;
                        for d in rows {
                            buf.clear();
                            encode(&convert::diagnostics_to_wire(d), &mut buf)?;
                            put(&mut w, &mut sum, (cid, d.step as u32, log_time(d.t)), &buf)
                                .map_err(mcap_err)?;
                        }
                        None
                    }
                    Job::Frame(f) => {
                        encode(
                            &convert::frame_to_wire(
                                f,
                                self.opts.f32_velocities,
                                energies_of(f, self.opts.energies)?.as_deref(),
                            ),
                            &mut buf,
                        )?;
                        Some((topics::FRAMES, log_time(f.t), f.step as u32))
                    }
                    Job::Checkpoint(c) => {
                        encode(&convert::checkpoint_to_wire(c), &mut buf)?;
                        Some((topics::CHECKPOINTS, log_time(c.t), c.step as u32))
                    }
                    Job::Tracers(s) => {
                        encode(s, &mut buf)?;
                        Some((topics::TRACERS, log_time(s.t), s.step as u32))
                    }
                    Job::Raw {
                        topic,
                        log_time,
                        sequence,
                        data,
                    } => {
                        buf.extend_from_slice(data);
                        Some((topic.as_str(), *log_time, *sequence))
                    }
                };
                if let Some((topic, t, seq)) = single {
                    put(&mut w, &mut sum, (self.channel(topic)?, seq, t), &buf)
                        .map_err(mcap_err)?;
                }
                sum.busy_s += busy.elapsed().as_secs_f64();
                if let (Job::Frame(f), Some(&pc)) = (&job, self.channels.get(topics::PARTICLES)) {
                    buf.clear();
                    encode(&convert::frame_to_point_cloud(f), &mut buf)?;
                    put(&mut w, &mut sum, (pc, f.step as u32, log_time(f.t)), &buf)
                        .map_err(mcap_err)?;
                }
                if let Job::Frame(_) = job {
                    sum.frames += 1;
                    let (lock, cv) = &*self.frames;
                    if let Ok(mut n) = lock.lock() {
                        *n = n.saturating_sub(1);
                    }
                    cv.notify_all();
                }
            }
            if last_flush.elapsed() >= self.opts.flush_every {
                w.flush().map_err(mcap_err)?;
                last_flush = Instant::now();
            }
        }
        let s = w.finish().map_err(mcap_err)?;
        sum.chunks = s.chunk_indexes.len() as u32;
        let mut sink = w.into_inner();
        let io_err = |source| RecordError::Io {
            path: p.clone(),
            source,
        };
        std::io::Write::flush(&mut sink).map_err(io_err)?;
        sink.get_mut().get_ref().sync_all().map_err(io_err)?;
        sum.bytes_on_disk = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(sum)
    }
}

/// Writes one message (channel, sequence, log time, which is also its publish time) and
/// counts it in `sum`.
fn put(
    w: &mut Writer,
    sum: &mut RecordSummary,
    (channel_id, sequence, t): (u16, u32, u64),
    data: &[u8],
) -> Result<(), mcap::McapError> {
    let hdr = MessageHeader {
        channel_id,
        sequence,
        log_time: t,
        publish_time: t,
    };
    w.write_to_known_channel(&hdr, data)?;
    sum.messages += 1;
    sum.message_bytes += data.len() as u64;
    Ok(())
}

/// V_i of every particle of a frame, from a contact list built here (off the simulation thread).
/// A list that cannot be built is an error: a frame asked to carry energies never goes without
/// them silently.
fn energies_of<const D: usize>(
    f: &Frame<D>,
    wanted: bool,
) -> Result<Option<Vec<f64>>, RecordError> {
    if !wanted {
        return Ok(None);
    }
    let bx = softjam_core::PeriodicBox::<D>::new(f.box_side);
    let mut list = softjam_core::VerletList::<D>::new(0.05);
    list.build(&f.positions, &f.radii, &bx)
        .map_err(|source| RecordError::Energies {
            step: f.step,
            source,
        })?;
    Ok(Some(softjam_core::fields::particle_energies(
        &softjam_core::Harmonic,
        &f.positions,
        &f.radii,
        &list,
        &bx,
    )))
}

/// Appends the encoding of `m` to `buf`.
fn encode<M: Message>(m: &M, buf: &mut Vec<u8>) -> Result<(), RecordError> {
    m.encode(buf)
        .map_err(|e| RecordError::Stopped(e.to_string()))
}
