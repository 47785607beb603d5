//! Write → read back → compare, one behaviour per test.

use softjam_core::{Checkpoint, Diagnostics, Frame, RunHeader};
use softjam_record::{Compression, RecordOptions, Recorder, Replay, ReplayError};
use softjam_schema::wire;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softjam-record-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d.join(name)
}

fn header(n: usize) -> RunHeader {
    RunHeader {
        format_version: softjam_schema::FORMAT_VERSION,
        softjam_version: "test".into(),
        dim: 2,
        n: n as u64,
        box_side: 10.0,
        radii: (0..n).map(|i| if i < n / 2 { 1.0 } else { 1.4 }).collect(),
        config_toml: "version = 1\n".into(),
        ..Default::default()
    }
}

fn frame(n: usize, k: u64) -> Frame<2> {
    Frame {
        step: k,
        t: k as f64 * 0.5,
        box_side: 10.0,
        radii: header(n).radii,
        positions: (0..n)
            .map(|i| {
                [
                    (i as f64 * 0.37 + k as f64) % 10.0,
                    (i as f64 * 0.11) % 10.0,
                ]
            })
            .collect(),
        images: (0..n).map(|i| [i as i32 % 3 - 1, -(k as i32)]).collect(),
        velocities: (0..n)
            .map(|i| [1e-3 * i as f64, -2e-3 * k as f64])
            .collect(),
    }
}

fn diag(k: u64) -> Diagnostics {
    Diagnostics {
        step: k,
        t: k as f64 * 0.5,
        dt: 0.5,
        energy: 1.0 / (1.0 + k as f64),
        v_rms: 0.1,
        v_max: 0.3,
        dv_dt: -0.01,
        z: 4.0,
        rebuilds: k / 3,
        stages: 3,
        rejected: k % 2,
        error: 1e-3 / (1.0 + k as f64),
        rho: 7.5,
        power: 0.02,
        cg_iterations: 7 + k as u32,
        cg_residual: 3e-7,
    }
}

fn write(path: &PathBuf, compression: Compression, frames: u64) -> Vec<Frame<2>> {
    let opts = RecordOptions {
        compression,
        chunk_size: 64 << 10,
        ..RecordOptions::default()
    };
    let r = Recorder::<2>::create(path, &header(500), &opts).expect("create");
    let mut written = Vec::new();
    for k in 0..frames {
        r.diagnostics(&diag(k)).expect("diag");
        let f = frame(500, k);
        r.frame(f.clone()).expect("frame");
        written.push(f);
    }
    r.finish().expect("finish");
    written
}

#[test]
fn every_compression_reads_back_what_was_written() {
    for c in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let path = tmp(&format!("rt-{c:?}.mcap"));
        let written = write(&path, c, 12);
        let r = Replay::open(&path).expect("open");
        assert!(r.is_finished());
        assert_eq!(r.header().n, 500);
        let frames: Vec<Frame<2>> = r
            .frames::<2>()
            .expect("frames")
            .collect::<Result<_, _>>()
            .expect("decode");
        assert_eq!(frames, written);
        let (d, trunc) = r.diagnostics(false).expect("diagnostics");
        assert!(trunc.is_none());
        assert_eq!(d, (0..12).map(diag).collect::<Vec<_>>());
        let st = r.stats().expect("stats");
        assert_eq!(st.topics["/frames"].messages, 12);
        assert_eq!(st.t_last, 5.5);
        let near = r.frame_nearest::<2>(2.6).expect("nearest");
        assert_eq!(near.t, 2.5);
    }
}

#[test]
fn a_truncated_file_gives_its_readable_prefix_and_says_why() {
    let path = tmp("trunc.mcap");
    write(&path, Compression::Zstd, 40);
    let bytes = std::fs::read(&path).expect("read");
    let cut = tmp("trunc-cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let r = Replay::open(&cut).expect("header chunk survives");
    assert!(!r.is_finished());
    let (rows, why) = r.diagnostics(true).expect("prefix");
    assert!(!rows.is_empty() && rows.len() < 40, "{} rows", rows.len());
    assert!(
        why.as_deref().is_some_and(|w| w.contains("truncated")),
        "{why:?}"
    );
    let strict = r.diagnostics(false).expect_err("strict read fails");
    assert!(matches!(strict, ReplayError::Truncated { .. }), "{strict}");
    // Frames read so far are exact.
    for (k, f) in r
        .frames::<2>()
        .expect("frames")
        .take_while(Result::is_ok)
        .enumerate()
    {
        assert_eq!(f.expect("ok"), frame(500, k as u64));
    }
}

#[test]
fn garbage_and_foreign_files_are_clear_errors() {
    let path = tmp("garbage.mcap");
    std::fs::write(&path, b"this is not a recording at all").expect("write");
    let e = Replay::open(&path).err().expect("garbage");
    assert!(e.to_string().contains("not an MCAP recording"), "{e}");
    let e = Replay::open(&tmp("does-not-exist.mcap"))
        .err()
        .expect("missing");
    assert!(e.to_string().contains("cannot read"), "{e}");
    let path = tmp("cut-early.mcap");
    write(&path, Compression::Zstd, 3);
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..12]).expect("write");
    let e = Replay::open(&path).err().expect("too short");
    assert!(e.to_string().contains("no softjam run header"), "{e}");
    let ok = tmp("dim.mcap");
    write(&ok, Compression::Lz4, 2);
    let e = Replay::open(&ok)
        .expect("open")
        .frames::<3>()
        .err()
        .expect("wrong d");
    assert!(e.to_string().contains("d = 2"), "{e}");
}

#[test]
fn checkpoints_round_trip() {
    let path = tmp("cp.mcap");
    let r = Recorder::<2>::create(&path, &header(4), &RecordOptions::default()).expect("create");
    let cp = Checkpoint::<2> {
        step: 9,
        t: 4.5,
        box_side: 10.0,
        skin: 0.3,
        ids: vec![2, 0, 3, 1],
        radii: vec![1.4, 1.0, 1.4, 1.0],
        positions: vec![[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]],
        images: vec![[0, 0], [1, -1], [0, 2], [0, 0]],
        build_positions: vec![[1.1, 2.0], [3.0, 4.0], [5.0, 6.1], [7.0, 8.0]],
        builds: 17,
        previous: Some((4.4, 0.25)),
        forces: vec![[0.1, -0.2], [0.0, 0.0], [3e-9, 1.0], [-1.0, 2.5]],
        step_state: softjam_core::StepState {
            h: 2.5,
            h_prev: 1.25,
            err_prev: 0.7,
            stages: 12,
            rejected: 1,
            error: 3.5e-4,
            probe_rho: 2.75,
            probe_iterations: 31,
        },
        probe: vec![[0.5, -0.25], [1e-3, 0.0], [-0.1, 0.2], [0.0, 7.0]],
    };
    r.checkpoint(&cp).expect("checkpoint");
    r.finish().expect("finish");
    let back = Replay::open(&path)
        .expect("open")
        .last_checkpoint::<2>()
        .expect("read");
    assert_eq!(back, Some(cp));
}

/// A full disk: the error surfaces at the next call or at finish, and nothing is swallowed.
#[test]
fn a_failing_disk_is_an_error_not_a_warning() {
    let full = std::path::Path::new("/dev/full");
    if !full.exists() {
        softjam_tests::skip("/dev/full is not available here");
        return;
    }
    let opts = RecordOptions {
        chunk_size: 4096,
        ..RecordOptions::default()
    };
    let r = match Recorder::<2>::create(full, &header(500), &opts) {
        Err(e) => {
            assert!(e.to_string().contains("/dev/full"), "{e}");
            return;
        }
        Ok(r) => r,
    };
    let mut failed = false;
    for k in 0..200 {
        if r.frame(frame(500, k)).is_err() {
            failed = true;
            break;
        }
    }
    let fin = r.finish();
    assert!(failed || fin.is_err(), "writing to a full disk must fail");
    if let Err(e) = fin {
        assert!(
            e.to_string().contains("No space") || e.to_string().contains("stopped"),
            "{e}"
        );
    }
}

#[cfg(feature = "polars")]
#[test]
fn diagnostics_as_a_polars_frame() {
    let path = tmp("polars.mcap");
    write(&path, Compression::Zstd, 5);
    let (df, why) = Replay::open(&path)
        .expect("open")
        .diagnostics_frame(false)
        .expect("frame");
    assert!(why.is_none());
    assert_eq!(df.height(), 5);
    let e = df
        .column("energy")
        .expect("energy")
        .f64()
        .expect("f64")
        .get(4)
        .expect("row");
    assert_eq!(e, diag(4).energy);
    // Every field of a row is a column, the DPD solver's among them.
    let its = df
        .column("cg_iterations")
        .expect("cg_iterations")
        .u32()
        .expect("u32")
        .get(4)
        .expect("row");
    assert_eq!(its, diag(4).cg_iterations);
    for name in ["stages", "rejected", "error", "rho", "power", "cg_residual"] {
        assert!(df.column(name).is_ok(), "no column {name}");
    }
}

#[test]
fn frames_can_carry_particle_energies() {
    use prost::Message;
    let path = tmp("energies.mcap");
    let opts = RecordOptions {
        energies: true,
        ..RecordOptions::default()
    };
    let r = Recorder::<2>::create(&path, &header(500), &opts).expect("create");
    let f = frame(500, 1);
    r.frame(f.clone()).expect("frame");
    r.finish().expect("finish");
    let rp = Replay::open(&path).expect("open");
    let w: wire::Frame = rp
        .topic::<wire::Frame>("/frames")
        .expect("topic")
        .next()
        .expect("one")
        .expect("decodes");
    assert_eq!(w.energies.len(), 500);
    let bx = softjam_core::PeriodicBox::<2>::new(10.0);
    let total = softjam_core::fields::energy_brute_force(
        &softjam_core::Harmonic,
        &f.positions,
        &f.radii,
        &bx,
    );
    assert!((w.energies.iter().sum::<f64>() - total).abs() < 1e-9 * total.max(1.0));
    let _ = w.encoded_len();
}

/// Energies asked for and impossible to compute (a box too small for the frame's contact list)
/// are an error that names the step, not a frame silently written without them.
#[test]
fn energies_that_cannot_be_computed_are_an_error() {
    let path = tmp("energies-bad.mcap");
    let opts = RecordOptions {
        energies: true,
        ..RecordOptions::default()
    };
    let r = Recorder::<2>::create(&path, &header(4), &opts).expect("create");
    let mut f = frame(4, 3);
    f.box_side = 1.0;
    f.positions = vec![[0.1, 0.1], [0.5, 0.5], [0.9, 0.2], [0.3, 0.8]];
    let sent = r.frame(f);
    let finished = r.finish();
    let message = match (sent, finished) {
        (Err(e), _) => e.to_string(),
        (Ok(()), Err(e)) => e.to_string(),
        (Ok(()), Ok(_)) => panic!("a frame without its energies was written as if complete"),
    };
    assert!(
        message.contains("energies") && message.contains("step 3"),
        "{message}"
    );
}

/// The header is in a chunk of its own and on disk as soon as the recorder exists, so a run
/// whose first frame never reaches the disk (killed, or a full disk) still leaves a file that
/// says what it is.
#[test]
fn the_header_is_on_disk_before_anything_else() {
    let path = tmp("early.mcap");
    let r = Recorder::<2>::create(&path, &header(4), &RecordOptions::default()).expect("create");
    let early = Replay::open(&path).expect("an unfinished file with its header");
    assert_eq!(early.header().n, 4);
    assert!(!early.is_finished());
    drop(early);
    r.finish().expect("finish");
}

/// Values no writer produces, in messages that decode: a header whose box side is NaN or
/// whose tracer ids are past n is refused on open, naming the field; a frame whose box side is
/// zero or whose position is infinite is an error on read, not a panic further on.
#[test]
fn corrupt_values_are_named_not_panics() {
    let path = tmp("bad-header.mcap");
    let mut h = header(4);
    h.box_side = f64::NAN;
    let r = Recorder::<2>::create(&path, &h, &RecordOptions::default()).expect("create");
    r.finish().expect("finish");
    let e = Replay::open(&path).err().expect("refused").to_string();
    assert!(e.contains("box_side") && e.contains("NaN"), "{e}");
    // A recording (and so its checkpoints) from a format this build does not know.
    let mut h = header(4);
    h.format_version = softjam_schema::FORMAT_VERSION + 1;
    let r = Recorder::<2>::create(&path, &h, &RecordOptions::default()).expect("create");
    r.finish().expect("finish");
    let e = Replay::open(&path).err().expect("refused").to_string();
    assert!(
        e.contains("format_version") && e.contains("written by softjam"),
        "{e}"
    );
    let mut h = header(4);
    h.tracer_ids = vec![1, 7];
    let r = Recorder::<2>::create(&path, &h, &RecordOptions::default()).expect("create");
    r.finish().expect("finish");
    let e = Replay::open(&path).err().expect("refused").to_string();
    assert!(e.contains("tracer_ids") && e.contains('7'), "{e}");
    for (k, spoil) in [
        |f: &mut Frame<2>| f.box_side = 0.0,
        |f: &mut Frame<2>| f.positions[2][1] = f64::INFINITY,
    ]
    .into_iter()
    .enumerate()
    {
        let path = tmp(&format!("bad-frame-{k}.mcap"));
        let r =
            Recorder::<2>::create(&path, &header(4), &RecordOptions::default()).expect("create");
        let mut f = frame(4, 1);
        spoil(&mut f);
        r.frame(f).expect("frame");
        r.finish().expect("finish");
        let rp = Replay::open(&path).expect("the header is fine");
        let got: Vec<_> = rp.frames::<2>().expect("topic").collect();
        let e = got[0].as_ref().err().expect("refused").to_string();
        assert!(e.contains("box_side") || e.contains("positions"), "{e}");
    }
}

/// The top-level records of an MCAP file: (opcode, offset of the record, length of its body).
fn records(b: &[u8]) -> Vec<(u8, usize, usize)> {
    let (mut i, mut out) = (8, Vec::new());
    while i + 9 <= b.len() {
        let len = u64::from_le_bytes(b[i + 1..i + 9].try_into().expect("8")) as usize;
        out.push((b[i], i, len));
        if b[i] == 0x0F {
            break;
        }
        i += 9 + len;
    }
    out
}

const CHUNK: u8 = 0x06;
/// Offsets inside a chunk's body: start and end time, then the uncompressed size and CRC.
const UNCOMPRESSED_SIZE: usize = 16;
const UNCOMPRESSED_CRC: usize = 24;

/// A recording as the recorder writes it, with frames, diagnostics and a checkpoint.
fn sample_recording(compression: Compression) -> Vec<u8> {
    let path = tmp(&format!("sample-{compression:?}.mcap"));
    let opts = RecordOptions {
        compression,
        chunk_size: 16 << 10,
        ..RecordOptions::default()
    };
    let r = Recorder::<2>::create(&path, &header(200), &opts).expect("create");
    for k in 0..8 {
        r.diagnostics(&diag(k)).expect("diag");
        r.frame(frame(200, k)).expect("frame");
    }
    let n = 200;
    r.checkpoint(&Checkpoint::<2> {
        step: 8,
        t: 4.0,
        box_side: 10.0,
        skin: 0.3,
        ids: (0..n as u32).collect(),
        radii: header(n).radii,
        positions: frame(n, 8).positions,
        images: vec![[0, 0]; n],
        build_positions: frame(n, 8).positions,
        builds: 3,
        previous: None,
        forces: vec![[0.0, 0.0]; n],
        step_state: softjam_core::StepState::default(),
        probe: Vec::new(),
    })
    .expect("checkpoint");
    r.finish().expect("finish");
    std::fs::read(&path).expect("read back")
}

/// Everything a reader of a recording does, on one file; errors are fine, panics are not.
fn read_everything(bytes: Vec<u8>) -> Result<(), ReplayError> {
    let r = Replay::from_bytes(bytes, "corrupt.mcap")?;
    let _ = r.stats();
    let _ = r.diagnostics(true);
    let _ = r.last_checkpoint::<2>();
    let _ = r.frame_nearest::<2>(2.0);
    if let Ok(frames) = r.frames::<2>() {
        frames.for_each(drop);
    }
    r.verify().map(drop)
}

/// SplitMix64: the corruptions are the same on every run.
fn splitmix(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A user's experiment, as a test: copies of a recording with 1–16 random bytes changed (every
/// tenth also cut short), for each compression, and once more with the chunk CRCs zeroed so
/// that the garbage reaches the decompressors and the protobuf decoders. Before the replay
/// bounded its own chunk reading, about one copy in ten aborted the process ("memory
/// allocation of 2363334597645973401 bytes failed").
#[test]
fn corrupted_copies_are_errors_not_aborts() {
    let mut seed = 7u64;
    for c in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let good = sample_recording(c);
        read_everything(good.clone()).expect("the intact file verifies");
        for zero_crcs in [false, true] {
            let mut base = good.clone();
            if zero_crcs {
                for (op, at, _) in records(&good) {
                    if op == CHUNK {
                        base[at + 9 + UNCOMPRESSED_CRC..at + 13 + UNCOMPRESSED_CRC].fill(0);
                    }
                }
                read_everything(base.clone()).expect("a file without CRCs verifies");
            }
            let mut errors = 0;
            for k in 0..60 {
                let mut b = base.clone();
                for _ in 0..1 + splitmix(&mut seed) % 16 {
                    let i = (splitmix(&mut seed) % b.len() as u64) as usize;
                    b[i] = splitmix(&mut seed) as u8;
                }
                if k % 10 == 0 {
                    b.truncate((splitmix(&mut seed) % b.len() as u64) as usize);
                }
                errors += usize::from(read_everything(b).is_err());
            }
            assert!(
                errors > 10,
                "{c:?}: only {errors} of 60 corrupt copies failed to verify"
            );
        }
    }
}

/// A chunk header that claims 2⁶² uncompressed bytes, and a record inside an uncompressed
/// chunk that claims 2⁶² bytes, are named as corrupt before anything is allocated.
#[test]
fn corrupt_lengths_are_refused_before_allocating() {
    let good = sample_recording(Compression::Zstd);
    let chunks: Vec<_> = records(&good)
        .into_iter()
        .filter(|r| r.0 == CHUNK)
        .collect();
    assert!(chunks.len() > 2, "{} chunks", chunks.len());
    // The last chunk (frames), then every chunk: the one with the header too.
    let mut b = good.clone();
    let at = chunks[chunks.len() - 1].1 + 9 + UNCOMPRESSED_SIZE;
    b[at..at + 8].copy_from_slice(&(1u64 << 62).to_le_bytes());
    let e = read_everything(b).expect_err("refused").to_string();
    assert!(e.contains("corrupt size"), "{e}");
    let mut b = good.clone();
    for (_, at, _) in &chunks {
        let at = at + 9 + UNCOMPRESSED_SIZE;
        b[at..at + 8].copy_from_slice(&(1u64 << 62).to_le_bytes());
    }
    let e = read_everything(b).expect_err("refused").to_string();
    assert!(
        e.contains("no softjam run header") && e.contains("corrupt size"),
        "{e}"
    );

    let good = sample_recording(Compression::None);
    let (_, at, _) = records(&good)
        .into_iter()
        .filter(|r| r.0 == CHUNK)
        .last()
        .expect("a chunk");
    let mut b = good.clone();
    b[at + 9 + UNCOMPRESSED_CRC..at + 13 + UNCOMPRESSED_CRC].fill(0);
    // The chunk body: times, size, CRC, compression string (4-byte length + bytes), then the
    // records' length and the first record (opcode, then its length).
    let comp_len = u32::from_le_bytes(b[at + 37..at + 41].try_into().expect("4")) as usize;
    let first = at + 41 + comp_len + 8;
    b[first + 1..first + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    let e = read_everything(b).expect_err("refused").to_string();
    assert!(e.contains("claims"), "{e}");
}

/// Frames of 40 000 particles are chunks of ~1.9 MB, which `frame_messages` decompresses
/// ahead of the reader on other threads, into buffers it reuses once no message holds them.
/// Holding every message at once (no buffer can be reused) and decoding them one at a time
/// (each is reused) must both give the frames as written, in order; a chunk corrupted in the
/// middle of the read-ahead is reported where the reader reaches it, after the frames before.
#[test]
fn frames_decompressed_ahead_read_back_in_order() {
    let n = 40_000;
    let radii = header(n).radii;
    let decode = |m: &softjam_record::RawMessage<'_>| {
        softjam_schema::fast_frame::frame_from_bytes::<2>(m, &radii).expect("decode")
    };
    for c in [Compression::Zstd, Compression::Lz4] {
        let path = tmp(&format!("ahead-{c:?}.mcap"));
        // Chunks of one frame each: a chunk is closed once it passes 1 MiB.
        let opts = RecordOptions {
            compression: c,
            chunk_size: 1 << 20,
            ..RecordOptions::default()
        };
        let r = Recorder::<2>::create(&path, &header(n), &opts).expect("create");
        let written: Vec<Frame<2>> = (0..7).map(|k| frame(n, k)).collect();
        for f in &written {
            r.frame(f.clone()).expect("frame");
        }
        r.finish().expect("finish");
        let replay = Replay::open(&path).expect("open");
        let held: Vec<_> = replay
            .frame_messages()
            .collect::<Result<_, _>>()
            .expect("messages");
        assert!(
            held.iter().all(|m| m.len() > 1 << 20),
            "chunks too small to be read ahead"
        );
        let decoded: Vec<Frame<2>> = held.iter().map(decode).collect();
        assert_eq!(decoded, written, "{c:?}: every message held");
        drop(held);
        for _ in 0..2 {
            let one_by_one: Vec<Frame<2>> = replay
                .frame_messages()
                .map(|m| decode(&m.expect("message")))
                .collect();
            assert_eq!(one_by_one, written, "{c:?}: buffers reused");
        }
        assert_eq!(
            replay
                .frames::<2>()
                .expect("frames")
                .collect::<Result<Vec<_>, _>>()
                .expect("typed"),
            written
        );
        // Corrupt the fourth frame's chunk: three frames, then the reason.
        let mut bytes = std::fs::read(&path).expect("read");
        let chunks: Vec<_> = records(&bytes)
            .into_iter()
            .filter(|&(op, at, _)| {
                let size = &bytes[at + 9 + UNCOMPRESSED_SIZE..at + 9 + UNCOMPRESSED_SIZE + 8];
                op == CHUNK && u64::from_le_bytes(size.try_into().expect("8")) > 1 << 20
            })
            .collect();
        let (_, at, len) = chunks[3];
        bytes[at + 9 + len / 2] ^= 0x5a;
        let r = Replay::from_bytes(bytes, "corrupt.mcap").expect("header intact");
        let got: Vec<_> = r.frame_messages().collect();
        assert_eq!(got.len(), 4, "{c:?}");
        for (m, w) in got.iter().zip(&written).take(3) {
            assert_eq!(&decode(m.as_ref().expect("intact frame")), w);
        }
        assert!(
            // Messages counted: the header and three frames.
            matches!(&got[3], Err(ReplayError::Truncated { messages: 4, .. })),
            "{c:?}: {:?}",
            got[3].as_ref().err()
        );
    }
}

/// The file appears at its path only once its header is on disk (it is written under a hidden
/// name and renamed), so a run killed in its first moments never leaves an unreadable file.
#[test]
fn a_new_recording_appears_with_its_header_and_leaves_no_staging_file() {
    let dir = tmp("staging");
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("new.mcap");
    let r = Recorder::<2>::create(&path, &header(4), &RecordOptions::default()).expect("create");
    let names: Vec<_> = std::fs::read_dir(&dir)
        .expect("list")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert_eq!(
        names,
        ["new.mcap"],
        "only the recording, under its own name"
    );
    let h = Replay::open(&path)
        .expect("readable while running")
        .header()
        .clone();
    assert_eq!(h.n, 4);
    r.finish().expect("finish");
    let e = Recorder::<2>::create(
        &dir.join("no/such/dir.mcap"),
        &header(4),
        &RecordOptions::default(),
    )
    .err()
    .expect("a missing folder is an error");
    assert!(e.to_string().contains("no/such/dir.mcap"), "{e}");
    assert_eq!(
        std::fs::read_dir(&dir).expect("list").count(),
        1,
        "nothing left behind"
    );
    // A symlink is written through, never replaced by a file of its own.
    let target = dir.join("target.mcap");
    let link = dir.join("link.mcap");
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    let r = Recorder::<2>::create(&link, &header(4), &RecordOptions::default()).expect("create");
    r.finish().expect("finish");
    let m = std::fs::symlink_metadata(&link).expect("stat");
    assert!(m.file_type().is_symlink(), "the link is still a link");
    assert_eq!(Replay::open(&target).expect("target").header().n, 4);
}
