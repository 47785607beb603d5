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
use std::io::Read;
use std::ops::{Deref, Range};
use std::sync::Arc;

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

/// A message's bytes: in the file, or in a decompressed chunk that its messages share (a
/// frame is not copied out of its chunk).
pub(crate) enum Data<'a> {
    File(&'a [u8]),
    Chunk(Arc<Vec<u8>>, Range<usize>),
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
    Owned(Arc<Vec<u8>>),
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
    release: Box<dyn Fn(usize, usize) + 'a>,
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
    pub(crate) fn new(file: &'a [u8], release: Box<dyn Fn(usize, usize) + 'a>) -> Self {
        Self {
            file,
            at: 8.min(file.len()),
            chunk: Chunk::File(&[]),
            pos: 0,
            cut: None,
            done: false,
            release,
        }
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
            self.at = body.end;
            let body = &self.file[body];
            match op {
                OP_CHUNK => {
                    if let Err(e) = self.open_chunk(body, false) {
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
        self.at = self.file.len();
        self.chunk = Chunk::File(&[]);
        self.pos = 0;
        Some(Err(why))
    }

    /// Decompresses a chunk (as much of it as there is, when `partial`) and checks its CRC.
    fn open_chunk(&mut self, body: &'a [u8], partial: bool) -> Result<(), String> {
        let head = chunk_head(body, partial)?;
        // The previous chunk's buffer, when no message of it is still held.
        let spare = match std::mem::replace(&mut self.chunk, Chunk::File(&[])) {
            Chunk::Owned(v) => Arc::try_unwrap(v).ok(),
            Chunk::File(_) => None,
        };
        let chunk = decompress(head.compression, head.size, head.records, spare, partial)?;
        if let Chunk::Owned(_) = chunk {
            let at = head.records.as_ptr() as usize - self.file.as_ptr() as usize;
            (self.release)(at, head.records.len());
        }
        if head.crc != 0 && !partial {
            let crc = crc32fast::hash(chunk.bytes());
            if crc != head.crc {
                return Err(format!(
                    "a chunk's CRC is {crc:#010x}, its header says {:#010x} (corrupt data)",
                    head.crc
                ));
            }
        }
        self.chunk = chunk;
        self.pos = 0;
        Ok(())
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

/// `spare` is a buffer to reuse.
/// When `partial`, `data` is cut short: what it decompresses to is kept, up to the error.
fn decompress<'a>(
    compression: &str,
    size: u64,
    data: &'a [u8],
    spare: Option<Vec<u8>>,
    partial: bool,
) -> Result<Chunk<'a>, String> {
    let compressed = data.len() as u64;
    if compression.is_empty() {
        if size != compressed && !partial {
            return Err(format!(
                "an uncompressed chunk holds {compressed} bytes but says {size}"
            ));
        }
        return Ok(Chunk::File(data));
    }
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
    Ok(Chunk::Owned(Arc::new(out)))
}

/// Reads `r` to its end or its first error, keeping one byte past `size` at most, so that a
/// longer stream is told from an exact one. What was read stays in `out` either way.
fn read_at_most(r: impl Read, size: usize, out: &mut Vec<u8>) -> std::io::Result<()> {
    r.take(size as u64 + 1).read_to_end(out).map(drop)
}
