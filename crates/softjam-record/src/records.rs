//! The messages of a mapped MCAP file, with every allocation bounded by what the file holds.
//!
//! `mcap::read::RawMessageStream` sizes its buffers from length fields inside a chunk's
//! decompressed bytes; a corrupt chunk decompresses to garbage whose "length" can ask for
//! exabytes, and the process aborts. Here records are split by hand, every length checked
//! against the bytes that remain; each chunk is decompressed into a buffer of its declared
//! size (refused when that size is beyond what its compressed bytes can expand to, reserved
//! fallibly), its CRC checked when the writer stored one, and its messages handed out as
//! slices of it. A chunk cut by the end of the file (a killed run) gives the whole records
//! that its available bytes decompress to, then the reason the file ends.

use mcap::records::MessageHeader;
use std::collections::VecDeque;
use std::io::Read;
use std::ops::{Deref, Range};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The bytes of a whole file, shared with the threads that decompress chunks ahead.
pub(crate) type Source = Arc<dyn AsRef<[u8]> + Send + Sync>;

/// The least uncompressed size of a chunk worth decompressing ahead on a thread of its own:
/// a frame of 10⁶ particles is one chunk of ~34 MB that takes ~40 ms to decompress, which
/// the reader overlaps with its own work on the previous frame; small chunks (diagnostics)
/// are decompressed in place.
const AHEAD_MIN_BYTES: u64 = 1 << 20;

/// The most a chunk can expand, by its format: a zstd block of 128 KiB repeating one byte is
/// 4 bytes (2¹⁵×), and an lz4 sequence expands at most about 255×. (Real chunks can come
/// close: the header's radii, two values repeated 10⁶ times, compress 4800×.) A size beyond
/// that is corrupt and refused before anything is allocated; one within it is reserved
/// fallibly and only the pages actually decompressed are touched.
fn max_ratio(compression: &str) -> u64 {
    if compression == "lz4" {
        1 << 10
    } else {
        1 << 15
    }
}
const SLACK: u64 = 1 << 20;

const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;

type Pool = std::sync::Mutex<Vec<Vec<u8>>>;

/// A decompressed chunk. Its buffer goes back to the reader that made it once the last
/// message borrowing it is dropped, to be decompressed into again: a fresh buffer of tens of
/// MB costs a page fault per 4 KiB (and one that large is mapped and unmapped by malloc
/// each time).
pub struct ChunkBuf {
    bytes: Vec<u8>,
    pool: std::sync::Weak<Pool>,
}

impl Deref for ChunkBuf {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.bytes
    }
}

impl Drop for ChunkBuf {
    fn drop(&mut self) {
        if let Some(pool) = self.pool.upgrade() {
            if let Ok(mut spare) = pool.lock() {
                // One spare feeds the next chunk decompressed ahead; more would only stay
                // resident.
                if spare.is_empty() {
                    spare.push(std::mem::take(&mut self.bytes));
                }
            }
        }
    }
}

/// A message's bytes: in the file, or in a decompressed chunk that its messages share (a
/// frame is not copied out of its chunk).
pub(crate) enum Data<'a> {
    File(&'a [u8]),
    Chunk(Arc<ChunkBuf>, Range<usize>),
}

impl Deref for Data<'_> {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Data::File(s) => s,
            Data::Chunk(c, r) => &c[r.clone()],
        }
    }
}

/// A chunk's records: the file's bytes when it was stored uncompressed.
enum Chunk<'a> {
    File(&'a [u8]),
    Owned(Arc<ChunkBuf>),
}

impl Chunk<'_> {
    fn bytes(&self) -> &[u8] {
        match self {
            Chunk::File(s) => s,
            Chunk::Owned(v) => v,
        }
    }
}

/// One record that a reader of messages needs.
pub(crate) enum Item<'a> {
    Channel {
        id: u16,
        topic: String,
    },
    Message {
        header: MessageHeader,
        data: Data<'a>,
    },
}

pub(crate) struct Records<'a> {
    file: &'a [u8],
    /// Offset of the next top-level record.
    at: usize,
    chunk: Chunk<'a>,
    pos: usize,
    /// Why reading ends, once the salvaged part of a chunk cut by the end of the file is read.
    cut: Option<String>,
    done: bool,
    /// Called with (offset, length) of a compressed chunk's bytes once they are decompressed,
    /// so the caller can drop them from memory (a mapped file's pages count as resident).
    release: Box<dyn Fn(usize, usize) + Send + 'a>,
    /// The file again, owned, when chunks may be decompressed ahead on other threads, and how
    /// many at most at once (each holds a chunk's buffer).
    source: Option<(Source, usize)>,
    /// Chunks being decompressed ahead, in file order: the offset of each chunk record and
    /// its decompressed, CRC-checked records.
    ahead: VecDeque<(usize, JoinHandle<Result<Vec<u8>, String>>)>,
    /// Where the look for the next chunk to decompress ahead goes on from.
    scan: usize,
    /// Buffers of chunks whose messages are all dropped, to decompress into again.
    spare: Arc<Pool>,
}

/// A record at `pos` of `bytes`: its opcode and the range of its body, or why it is not whole.
fn split(bytes: &[u8], pos: usize) -> Result<(u8, Range<usize>), String> {
    let rest = &bytes[pos..];
    if rest.len() < 9 {
        return Err(format!(
            "{} bytes at offset {pos} are not a whole record",
            rest.len()
        ));
    }
    let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
    match usize::try_from(len).ok().filter(|&l| l <= rest.len() - 9) {
        Some(l) => Ok((rest[0], pos + 9..pos + 9 + l)),
        // The MCAP writer fills a chunk's length in when it closes the chunk.
        None if len == u64::MAX => Err(format!(
            "the record at offset {pos} is a chunk still open (its length is not written yet: \
             the writer is inside it, or was killed there)"
        )),
        None => Err(format!(
            "a record at offset {pos} claims {len} bytes, but only {} remain",
            rest.len() - 9
        )),
    }
}

/// A chunk's header fields and its records' bytes (fewer than declared when `partial`).
struct ChunkHead<'a> {
    size: u64,
    crc: u32,
    compression: &'a str,
    records: &'a [u8],
}

fn chunk_head(body: &[u8], partial: bool) -> Result<ChunkHead<'_>, String> {
    let short = || "a chunk's header is cut short".to_string();
    let u64_at = |i: usize| -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            body.get(i..i + 8).ok_or_else(short)?.try_into().expect("8"),
        ))
    };
    let size = u64_at(16)?;
    let crc = u32::from_le_bytes(body.get(24..28).ok_or_else(short)?.try_into().expect("4"));
    let n = u32::from_le_bytes(body.get(28..32).ok_or_else(short)?.try_into().expect("4")) as usize;
    let compression = body
        .get(32..32 + n)
        .and_then(|b| std::str::from_utf8(b).ok())
        .ok_or_else(|| "a chunk's compression name is cut short or not UTF-8".to_string())?;
    let len = u64_at(32 + n)?;
    let rest = &body[40 + n..];
    let records = match usize::try_from(len).ok().filter(|&l| l <= rest.len()) {
        Some(l) => &rest[..l],
        None if partial => rest,
        None => {
            return Err(format!(
                "a chunk claims {len} bytes of records, but holds {}",
                rest.len()
            ))
        }
    };
    Ok(ChunkHead {
        size,
        crc,
        compression,
        records,
    })
}

impl<'a> Records<'a> {
    /// `file` starts with the 8 magic bytes, which the caller has checked.
    /// With a `source` (the same bytes as `file`) and a depth, up to that many large chunks
    /// are decompressed ahead.
    pub(crate) fn new(
        file: &'a [u8],
        release: Box<dyn Fn(usize, usize) + Send + 'a>,
        source: Option<(Source, usize)>,
    ) -> Self {
        debug_assert!(source
            .as_ref()
            .is_none_or(|(s, _)| (**s).as_ref().as_ptr() == file.as_ptr()));
        Self {
            file,
            at: 8.min(file.len()),
            chunk: Chunk::File(&[]),
            pos: 0,
            cut: None,
            done: false,
            release,
            source,
            ahead: VecDeque::new(),
            scan: 8.min(file.len()),
            spare: Arc::default(),
        }
    }

    /// Starts decompressing the next large chunks after `self.at`, up to the depth at once.
    /// Stops at anything that is not a whole record: the reader reaches it in order and
    /// reports it there.
    fn read_ahead(&mut self) {
        let Some((source, depth)) = &self.source else {
            return;
        };
        self.scan = self.scan.max(self.at);
        while self.ahead.len() < *depth && self.scan < self.file.len() {
            let Ok((op, body)) = split(self.file, self.scan) else {
                return;
            };
            let at = self.scan;
            self.scan = body.end;
            match op {
                OP_DATA_END => return,
                OP_CHUNK => {}
                _ => continue,
            }
            let Ok(head) = chunk_head(&self.file[body.clone()], false) else {
                return;
            };
            if head.compression.is_empty() || head.size < AHEAD_MIN_BYTES {
                continue;
            }
            let source = source.clone();
            let spare = self.spare_buffer();
            let job = std::thread::spawn(move || {
                let file: &[u8] = (*source).as_ref();
                let head = chunk_head(&file[body], false)?;
                inflate(&head, spare, false)
            });
            self.ahead.push_back((at, job));
        }
    }

    /// The chunk record at `at` decompressed ahead, if it was (the reader reaches chunks in
    /// the order they were started).
    fn take_ahead(&mut self, at: usize) -> Option<Result<Vec<u8>, String>> {
        if !self.ahead.front().is_some_and(|(a, _)| *a == at) {
            return None;
        }
        let (_, job) = self.ahead.pop_front()?;
        Some(job.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
    }

    /// The next channel or message; `None` at the end of the data section. An error is the
    /// end too: the caller stops there.
    pub(crate) fn next(&mut self) -> Option<Result<Item<'a>, String>> {
        loop {
            if self.pos < self.chunk.bytes().len() {
                match self.inner_record() {
                    Ok(Some(item)) => return Some(Ok(item)),
                    Ok(None) => continue,
                    // The salvaged part of a cut chunk ends in a partial record.
                    Err(_) if self.cut.is_some() => self.pos = self.chunk.bytes().len(),
                    Err(e) => return self.fail(e),
                }
            }
            if let Some(why) = self.cut.take() {
                return self.fail(why);
            }
            if self.done {
                return None;
            }
            if self.at >= self.file.len() {
                return self.fail(format!(
                    "the file ends after {} bytes, without the record that closes its data",
                    self.file.len()
                ));
            }
            let (op, body) = match split(self.file, self.at) {
                Ok(r) => r,
                Err(why) if self.file[self.at] == OP_CHUNK => {
                    let body = &self.file[(self.at + 9).min(self.file.len())..];
                    self.at = self.file.len();
                    match self.open_chunk(body, true) {
                        Ok(()) => {
                            self.cut = Some(format!("the file is cut inside a chunk ({why})"));
                            continue;
                        }
                        Err(e) => return self.fail(format!("{why}; {e}")),
                    }
                }
                Err(why) => return self.fail(why),
            };
            let record_at = self.at;
            self.at = body.end;
            let body = &self.file[body];
            match op {
                OP_CHUNK => {
                    // The current chunk's buffer goes back to the pool if nothing holds it.
                    self.chunk = Chunk::File(&[]);
                    let done_ahead = self.take_ahead(record_at);
                    self.read_ahead();
                    let opened = match done_ahead {
                        Some(records) => records.and_then(|records| {
                            let head = chunk_head(body, false)?;
                            self.use_chunk(head.records, records);
                            Ok(())
                        }),
                        None => self.open_chunk(body, false),
                    };
                    if let Err(e) = opened {
                        return self.fail(e);
                    }
                }
                OP_CHANNEL | OP_MESSAGE => match record(op, body, Data::File) {
                    Ok(Some(item)) => return Some(Ok(item)),
                    Ok(None) => {}
                    Err(e) => return self.fail(e),
                },
                OP_DATA_END => {
                    self.done = true;
                    return None;
                }
                _ => {}
            }
        }
    }

    fn fail(&mut self, why: String) -> Option<Result<Item<'a>, String>> {
        self.done = true;
        self.ahead.clear();
        self.at = self.file.len();
        self.chunk = Chunk::File(&[]);
        self.pos = 0;
        Some(Err(why))
    }

    /// Decompresses a chunk (as much of it as there is, when `partial`) and checks its CRC.
    fn open_chunk(&mut self, body: &'a [u8], partial: bool) -> Result<(), String> {
        let head = chunk_head(body, partial)?;
        if head.compression.is_empty() {
            let (size, got) = (head.size, head.records.len() as u64);
            if size != got && !partial {
                return Err(format!(
                    "an uncompressed chunk holds {got} bytes but says {size}"
                ));
            }
            if !partial {
                check_crc(&head, head.records)?;
            }
            self.chunk = Chunk::File(head.records);
            self.pos = 0;
            return Ok(());
        }
        self.chunk = Chunk::File(&[]);
        let records = inflate(&head, self.spare_buffer(), partial)?;
        self.use_chunk(head.records, records);
        Ok(())
    }

    fn spare_buffer(&self) -> Option<Vec<u8>> {
        self.spare.lock().ok()?.pop()
    }

    /// Makes a decompressed chunk the current one and lets its `compressed` bytes (a slice
    /// of the file) go.
    fn use_chunk(&mut self, compressed: &[u8], records: Vec<u8>) {
        let at = compressed.as_ptr() as usize - self.file.as_ptr() as usize;
        (self.release)(at, compressed.len());
        self.chunk = Chunk::Owned(Arc::new(ChunkBuf {
            bytes: records,
            pool: Arc::downgrade(&self.spare),
        }));
        self.pos = 0;
    }

    /// Splits off the next record of the current chunk; `None` for one that is neither a
    /// channel nor a message.
    fn inner_record(&mut self) -> Result<Option<Item<'a>>, String> {
        let (op, body) = split(self.chunk.bytes(), self.pos)?;
        self.pos = body.end;
        match &self.chunk {
            Chunk::File(s) => record(op, &s[body], Data::File),
            Chunk::Owned(v) => {
                let msg = body.start + MESSAGE_HEADER_LEN..body.end;
                record(op, &v[body], |_| Data::Chunk(v.clone(), msg))
            }
        }
    }
}

/// A channel or message record from its body; `data` makes a message's bytes from the slice
/// after its header.
fn record<'a, 'b>(
    op: u8,
    body: &'b [u8],
    data: impl FnOnce(&'b [u8]) -> Data<'a>,
) -> Result<Option<Item<'a>>, String> {
    match op {
        OP_MESSAGE => {
            if body.len() < MESSAGE_HEADER_LEN {
                return Err(format!(
                    "a message record of {} bytes is shorter than its header",
                    body.len()
                ));
            }
            let u64_at = |i: usize| u64::from_le_bytes(body[i..i + 8].try_into().expect("8"));
            let header = MessageHeader {
                channel_id: u16::from_le_bytes([body[0], body[1]]),
                sequence: u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")),
                log_time: u64_at(6),
                publish_time: u64_at(14),
            };
            Ok(Some(Item::Message {
                header,
                data: data(&body[MESSAGE_HEADER_LEN..]),
            }))
        }
        // By hand: mcap's parser reserves a string's claimed length before reading it.
        OP_CHANNEL => {
            let bad = || "a channel record is cut short or its topic is not UTF-8".to_string();
            let id = u16::from_le_bytes(body.get(0..2).ok_or_else(bad)?.try_into().expect("2"));
            let n = u32::from_le_bytes(body.get(4..8).ok_or_else(bad)?.try_into().expect("4"));
            let topic = body
                .get(8..8 + n as usize)
                .and_then(|t| std::str::from_utf8(t).ok())
                .ok_or_else(bad)?;
            Ok(Some(Item::Channel {
                id,
                topic: topic.to_string(),
            }))
        }
        _ => Ok(None),
    }
}

fn check_crc(head: &ChunkHead<'_>, records: &[u8]) -> Result<(), String> {
    if head.crc == 0 {
        return Ok(());
    }
    let crc = crc32fast::hash(records);
    if crc != head.crc {
        return Err(format!(
            "a chunk's CRC is {crc:#010x}, its header says {:#010x} (corrupt data)",
            head.crc
        ));
    }
    Ok(())
}

/// A compressed chunk's records, CRC-checked; `spare` is a buffer to reuse. When `partial`,
/// the chunk is cut short: what it decompresses to is kept, up to the error, unchecked.
fn inflate(head: &ChunkHead<'_>, spare: Option<Vec<u8>>, partial: bool) -> Result<Vec<u8>, String> {
    let (compression, size, data) = (head.compression, head.size, head.records);
    let compressed = data.len() as u64;
    if size
        > compressed
            .saturating_mul(max_ratio(compression))
            .saturating_add(SLACK)
    {
        return Err(format!(
            "a chunk of {compressed} compressed bytes claims {size} uncompressed (corrupt size)"
        ));
    }
    let size = size as usize;
    let mut out = spare.unwrap_or_default();
    out.clear();
    out.try_reserve_exact(size)
        .map_err(|_| format!("cannot allocate {size} bytes for a chunk"))?;
    let got = match compression {
        // Into the reserved capacity: only the pages actually decompressed are touched.
        "zstd" if !partial => zstd::bulk::Decompressor::new()
            .and_then(|mut d| d.decompress_to_buffer(data, &mut out))
            .map(drop),
        "zstd" => zstd::stream::read::Decoder::with_buffer(data)
            .and_then(|d| read_at_most(d, size, &mut out)),
        "lz4" => lz4::Decoder::new(data).and_then(|d| read_at_most(d, size, &mut out)),
        other => return Err(format!("a chunk has unknown compression {other:?}")),
    };
    match got {
        Err(e) if !partial => {
            return Err(format!("a {compression} chunk does not decompress: {e}"))
        }
        _ if !partial && out.len() != size => {
            return Err(format!(
                "a {compression} chunk decompresses to {}{} bytes, its header says {size}",
                out.len(),
                if out.len() > size { " or more" } else { "" }
            ))
        }
        _ => {}
    }
    if !partial {
        check_crc(head, &out)?;
    }
    Ok(out)
}

/// Reads `r` to its end or its first error, keeping one byte past `size` at most, so that a
/// longer stream is told from an exact one. What was read stays in `out` either way.
fn read_at_most(r: impl Read, size: usize, out: &mut Vec<u8>) -> std::io::Result<()> {
    r.take(size as u64 + 1).read_to_end(out).map(drop)
}

#[cfg(test)]
mod tests {
    use super::split;

    /// A chunk whose length the writer has not filled in yet is told apart from a cut file.
    #[test]
    fn an_open_chunk_is_named_as_such() {
        let mut bytes = vec![0x06];
        bytes.extend_from_slice(&u64::MAX.to_le_bytes());
        bytes.extend_from_slice(&[0; 44]);
        let e = split(&bytes, 0).expect_err("not a whole record");
        assert!(e.contains("chunk still open"), "{e}");
        bytes[1..9].copy_from_slice(&100u64.to_le_bytes());
        let e = split(&bytes, 0).expect_err("not a whole record");
        assert!(e.contains("claims 100 bytes, but only 44 remain"), "{e}");
        bytes[1..9].copy_from_slice(&44u64.to_le_bytes());
        assert_eq!(split(&bytes, 0), Ok((0x06, 9..53)));
    }
}
