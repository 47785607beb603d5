//! The fuzz targets' inputs on the stable toolchain, in every test run: the seed corpus and
//! every input a fuzzer found a bug with (`fuzz/corpus/<target>`, `fuzz/regressions/<target>`)
//! go through the same functions the targets call. Each must end in a value or an error,
//! never a panic, and never allocate one block larger than a bound set by its own size (a
//! counting allocator watches: on Linux a huge allocation often "succeeds" without failing,
//! so only a measured bound catches it). Also: seeded mutations of the shipped run and
//! pipeline files, with `--set` strings, which the fuzz targets do not cover.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Records the largest single allocation since the last reset.
struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only records sizes.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        // SAFETY: same layout, as the caller promised for us.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: p came from System.alloc with this layout.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LARGEST.fetch_max(new, Ordering::Relaxed);
        // SAFETY: as for realloc's own contract.
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static ALLOC: Largest = Largest;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// The files of fuzz/corpus/<target> and fuzz/regressions/<target>.
fn inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for dir in ["corpus", "regressions"] {
        let d = root().join("fuzz").join(dir).join(target);
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for p in paths {
            let bytes = std::fs::read(&p).expect("read an input");
            out.push((p, bytes));
        }
    }
    assert!(!out.is_empty(), "no inputs for the fuzz target {target}");
    out
}

/// Runs `f` and checks its largest allocation against 64 × the input + 16 MiB (a chunk may
/// expand on decompression; nothing else should come near).
fn bounded(path: &Path, len: usize, f: impl FnOnce()) {
    LARGEST.store(0, Ordering::Relaxed);
    f();
    let largest = LARGEST.load(Ordering::Relaxed);
    let bound = 64 * len + (16 << 20);
    assert!(
        largest <= bound,
        "{}: one allocation of {largest} bytes for an input of {len}",
        path.display()
    );
}

#[test]
fn replay_inputs_are_read_without_panics_or_huge_allocations() {
    let mut ok = 0;
    for (p, bytes) in inputs("replay") {
        let len = bytes.len();
        bounded(&p, len, || {
            ok += usize::from(softjam_record::read_everything(bytes).is_ok());
        });
    }
    // The seed recordings themselves are intact.
    assert!(ok >= 5, "only {ok} inputs verified");
}

#[test]
fn frame_decoder_inputs_agree_between_the_fast_reader_and_prost() {
    use softjam_schema::fast_frame::agrees_with_prost;
    for (p, bytes) in inputs("frame_decoders") {
        let Some((&b, msg)) = bytes.split_first() else {
            continue;
        };
        let radii = vec![1.0; usize::from(b & 0x3f)];
        bounded(&p, bytes.len(), || {
            let r = if b & 0x40 == 0 {
                agrees_with_prost::<2>(msg, &radii)
            } else {
                agrees_with_prost::<3>(msg, &radii)
            };
            if let Err(e) = r {
                panic!("{}: {e}", p.display());
            }
        });
    }
}

#[test]
fn init_table_inputs_are_errors_or_tables() {
    for (p, bytes) in inputs("init_table") {
        bounded(&p, bytes.len(), || {
            let _ = softjam_sim::init::csv_table::<2>(&bytes[..], "t.csv");
            let _ = softjam_sim::init::csv_table::<3>(&bytes[..], "t.csv");
        });
    }
}

/// SplitMix64, so the mutations are the same on every run.
fn next(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Text with a few characters replaced, inserted or deleted, drawn from what TOML is made of.
fn mutate(text: &str, s: &mut u64) -> String {
    const ALPHABET: &[u8] = b"0123456789.-+eE=[]{}\",'\n #abnrtuxyz_";
    let mut b = text.as_bytes().to_vec();
    for _ in 0..1 + next(s) % 4 {
        let i = (next(s) % (b.len() as u64 + 1)) as usize;
        let c = ALPHABET[(next(s) % ALPHABET.len() as u64) as usize];
        match next(s) % 3 {
            0 if i < b.len() => b[i] = c,
            1 => b.insert(i, c),
            _ if i < b.len() => drop(b.remove(i)),
            _ => b.push(c),
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

#[test]
fn mutated_run_and_pipeline_files_are_errors_or_plans() {
    let dir = root().join("pipelines");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("pipelines/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let sets = [
        "run.n=65536",
        "sweep.phi=[0.9]",
        "run.n=-1",
        "run=3",
        "run.frames.times=[1e300, nan]",
        "name=\"x\"",
        "=",
        "a.b.c.d=[[[]]]",
        "run.rkc.tol=inf",
        "sweep.seed=[]",
    ];
    let mut s = 11u64;
    let (mut plans, mut tried) = (0, 0);
    for f in &files {
        let text = std::fs::read_to_string(f).expect("read");
        for k in 0..150 {
            let t = if k == 0 {
                text.clone()
            } else {
                mutate(&text, &mut s)
            };
            let set: Vec<String> = (0..next(&mut s) % 3)
                .map(|_| sets[(next(&mut s) % sets.len() as u64) as usize].to_string())
                .collect();
            tried += 1;
            if let Ok(p) = softjam_pipeline::plan::Pipeline::from_toml_with(&t, &set) {
                plans += usize::from(p.plan().is_ok());
            }
            if let Ok(c) = softjam_sim::RunConfig::from_toml(&t) {
                if let Ok(again) = c.to_toml() {
                    let back = softjam_sim::RunConfig::from_toml(&again)
                        .expect("a configuration's own TOML parses");
                    assert_eq!(format!("{back:?}"), format!("{c:?}"), "{}", f.display());
                }
                let _ = c.validate();
            }
        }
    }
    assert!(plans > 0 && plans < tried, "{plans} plans of {tried} files");
}

/// Parquet init tables with bytes changed, inserted, deleted or cut: each is read as a table or
/// refused with an error naming the file; none panics out of softjam or allocates without bound.
#[test]
fn mutated_parquet_init_tables_are_errors_or_tables() {
    let mut s = 5u64;
    let (mut tables, mut tried) = (0, 0);
    for (p, bytes) in inputs("init_parquet") {
        let mut whole = None;
        bounded(&p, bytes.len(), || {
            whole = Some(softjam_sim::init::parquet_table::<2>(&bytes, "t.parquet"));
        });
        let whole = whole.expect("ran");
        // The seed tables are tables; a regression (a fuzzer's finding) is an error, not a panic.
        if p.components().any(|c| c.as_os_str() == "regressions") {
            assert!(whole.is_err(), "{}: read as a table", p.display());
            continue;
        }
        assert!(whole.is_ok(), "{}: {:?}", p.display(), whole.err());
        for _ in 0..400 {
            let mut b = bytes.clone();
            for _ in 0..1 + next(&mut s) % 8 {
                let i = (next(&mut s) % b.len() as u64) as usize;
                match next(&mut s) % 4 {
                    0 => b[i] = next(&mut s) as u8,
                    1 => b.insert(i, next(&mut s) as u8),
                    2 => drop(b.remove(i)),
                    _ => b[i] ^= 1 << (next(&mut s) % 8),
                }
            }
            if next(&mut s) % 10 == 0 {
                b.truncate((next(&mut s) % b.len() as u64) as usize);
            }
            tried += 1;
            bounded(&p, b.len(), || {
                match softjam_sim::init::parquet_table::<2>(&b, "t.parquet") {
                    Ok(_) => tables += 1,
                    Err(e) => assert!(e.to_string().contains("t.parquet"), "{e}"),
                }
            });
        }
    }
    eprintln!("{tables} of {tried} mutated Parquet tables were still tables");
}
