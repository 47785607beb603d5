//! The recording's bytes (mapped, or in memory), whether the file was finished, and what its
//! header must hold before anything else is read.

use super::*;

/// True when the file ends with the closing magic bytes after a footer that points at a
/// summary section. Read by hand: mcap's summary parser reserves the lengths it reads.
pub(super) fn has_summary(b: &[u8]) -> bool {
    // The footer: opcode 0x02, length 20, summary start, summary offset start, CRC.
    const FOOTER: usize = 1 + 8 + 20;
    let Some(at) = b.len().checked_sub(8 + FOOTER).filter(|&at| at >= 8) else {
        return false;
    };
    let footer = &b[at..at + FOOTER];
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().expect("8 bytes"));
    &b[b.len() - 8..] == mcap::MAGIC
        && footer[0] == 0x02
        && footer[1..9] == 20u64.to_le_bytes()
        && summary_start >= 8
        && summary_start < at as u64
}

pub(super) fn map_file(path: &Path) -> Result<memmap2::Mmap, ReplayError> {
    let io = |source| ReplayError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    // SAFETY: the map is read-only; softjam never writes a recording it is reading, and a file
    // truncated underneath would fault as in any mmap reader (recordings are written once).
    #[allow(unsafe_code)]
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
    Ok(map)
}

/// What every reader relies on: a format this build reads, d = 2 or 3, a usable box, one finite positive radius per
/// particle, tracer ids among the particles.
pub(super) fn check_header(h: &RunHeader, path: &str) -> Result<(), ReplayError> {
    let bad = |field, value: String, allowed: String| ReplayError::BadHeader {
        path: path.to_string(),
        field,
        value,
        allowed,
    };
    let v = softjam_schema::FORMAT_VERSION;
    if !(1..=v).contains(&h.format_version) {
        return Err(bad(
            "format_version",
            h.format_version.to_string(),
            format!(
                "must be 1 ..= {v}, the formats this softjam ({}) reads; the file was written by softjam {:?}",
                env!("CARGO_PKG_VERSION"),
                h.softjam_version
            ),
        ));
    }
    if !(h.dim == 2 || h.dim == 3) {
        return Err(bad("dim", h.dim.to_string(), "must be 2 or 3".into()));
    }
    if !(h.box_side.is_finite() && h.box_side > 0.0) {
        return Err(bad(
            "box_side",
            h.box_side.to_string(),
            "must be finite and positive".into(),
        ));
    }
    if h.radii.len() as u64 != h.n {
        return Err(bad(
            "n",
            h.n.to_string(),
            format!("must equal the number of radii, {}", h.radii.len()),
        ));
    }
    if let Some(r) = h.radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(bad(
            "radii",
            r.to_string(),
            "must be finite and positive".into(),
        ));
    }
    if let Some(id) = h.tracer_ids.iter().find(|&&id| id as u64 >= h.n) {
        return Err(bad(
            "tracer_ids",
            id.to_string(),
            format!("must be below n = {}", h.n),
        ));
    }
    Ok(())
}

/// The bytes of a recording: a mapped file, or bytes already in memory.
pub(super) enum Bytes {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Bytes {
    /// Drops the pages of [at, at + len) from memory: a pass over a recording larger than
    /// the machine's memory would otherwise keep every page it read resident (and counted in
    /// the process's RSS) until the kernel needs them. Pages at the range's edges may go too;
    /// a later read faults them in again from the file.
    pub(super) fn release(&self, at: usize, len: usize) {
        #[cfg(unix)]
        if let Bytes::Map(m) = self {
            // SAFETY: the map is a read-only mapping of a file softjam does not write while
            // reading it; MADV_DONTNEED on it only drops pages, which later reads fault in
            // again with the same bytes (no private copies exist to be lost).
            #[allow(unsafe_code)]
            let _ =
                unsafe { m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, at, len) };
        }
        #[cfg(not(unix))]
        let _ = (at, len);
    }
}

impl AsRef<[u8]> for Bytes {
    fn as_ref(&self) -> &[u8] {
        self
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Map(m) => m,
            Bytes::Owned(v) => v,
        }
    }
}
