//! A bounded walk over a Parquet file's footer before Polars reads it.
//!
//! Polars' footer decoder (polars-parquet 0.55) sizes each Thrift list from its header with
//! `Vec::with_capacity(n)` before reading a single element, so a corrupt footer that claims
//! 2·10⁸ key-value pairs asks for 10 GB (found by the `init_parquet` fuzz target). Every
//! element of a Thrift compact list takes at least one byte, so a footer whose every list,
//! set, map and string fits in the bytes that follow it can only ask for a small multiple of
//! its own size. This walks the footer as generic Thrift (field types only, no schema) and
//! refuses one that does not; a valid footer passes unchanged to Polars.

/// Nesting deeper than this is refused: Parquet's own footer nests about six structs deep.
const MAX_DEPTH: usize = 32;

/// `Err` says what is wrong with the footer of `bytes`, a whole Parquet file.
pub(crate) fn check(bytes: &[u8]) -> Result<(), String> {
    let n = bytes.len();
    if n < 12 || &bytes[..4] != b"PAR1" || &bytes[n - 4..] != b"PAR1" {
        return Err("not a Parquet file (no `PAR1` magic at both ends)".into());
    }
    let len = u32::from_le_bytes([bytes[n - 8], bytes[n - 7], bytes[n - 6], bytes[n - 5]]);
    let len = len as usize;
    if len > n - 12 {
        return Err(format!(
            "the footer claims {len} bytes, but the file has {} after its header",
            n - 12
        ));
    }
    let mut walk = Walk {
        buf: &bytes[n - 8 - len..n - 8],
        at: 0,
    };
    walk.value(STRUCT, 0)
        .map_err(|e| format!("corrupt Parquet footer: {e}"))
}

const STRUCT: u8 = 12;

struct Walk<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Walk<'_> {
    fn left(&self) -> usize {
        self.buf.len() - self.at
    }

    fn byte(&mut self) -> Result<u8, String> {
        let b = *self
            .buf
            .get(self.at)
            .ok_or_else(|| format!("ends inside a value at byte {}", self.at))?;
        self.at += 1;
        Ok(b)
    }

    fn skip(&mut self, k: usize) -> Result<(), String> {
        if k > self.left() {
            return Err(format!(
                "a value of {k} bytes at byte {} runs past its end ({} left)",
                self.at,
                self.left()
            ));
        }
        self.at += k;
        Ok(())
    }

    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..70).step_by(7) {
            let b = self.byte()?;
            v |= u64::from(b & 0x7f) << shift.min(63);
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(format!("a varint longer than 10 bytes at byte {}", self.at))
    }

    /// A count of `n` elements that must each take at least one of the bytes left.
    fn count(&mut self, n: u64, what: &str) -> Result<u64, String> {
        if n > self.left() as u64 {
            return Err(format!(
                "a {what} of {n} elements at byte {} has {} bytes left",
                self.at,
                self.left()
            ));
        }
        Ok(n)
    }

    /// One value of compact type `t` (a struct's field type or a container's element type).
    fn value(&mut self, t: u8, depth: usize) -> Result<(), String> {
        if depth > MAX_DEPTH {
            return Err(format!(
                "nested deeper than {MAX_DEPTH} at byte {}",
                self.at
            ));
        }
        match t {
            // Booleans: in a struct the value is in the field header; in a list, one byte.
            1 | 2 => Ok(()),
            3 => self.skip(1),
            4..=6 => self.varint().map(drop),
            7 => self.skip(8),
            8 => {
                let k = self.varint()?;
                let k = self.count(k, "string")?;
                self.skip(k as usize)
            }
            9 | 10 => {
                let h = self.byte()?;
                let mut n = u64::from(h >> 4);
                if n == 15 {
                    n = self.varint()?;
                }
                let n = self.count(n, "list")?;
                let e = h & 0x0f;
                for _ in 0..n {
                    if e == 1 || e == 2 {
                        self.skip(1)?;
                    } else {
                        self.value(e, depth + 1)?;
                    }
                }
                Ok(())
            }
            11 => {
                let n = self.varint()?;
                let n = self.count(n, "map")?;
                if n == 0 {
                    return Ok(());
                }
                let kv = self.byte()?;
                for _ in 0..n {
                    for e in [kv >> 4, kv & 0x0f] {
                        if e == 1 || e == 2 {
                            self.skip(1)?;
                        } else {
                            self.value(e, depth + 1)?;
                        }
                    }
                }
                Ok(())
            }
            STRUCT => loop {
                let h = self.byte()?;
                let ft = h & 0x0f;
                if ft == 0 {
                    return Ok(());
                }
                if h >> 4 == 0 {
                    self.varint()?; // the field id, when it does not fit the delta
                }
                self.value(ft, depth + 1)?;
            },
            _ => Err(format!("unknown Thrift type {t} at byte {}", self.at)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::check;

    fn file(footer: &[u8]) -> Vec<u8> {
        let mut b = b"PAR1".to_vec();
        b.extend_from_slice(footer);
        b.extend_from_slice(&(footer.len() as u32).to_le_bytes());
        b.extend_from_slice(b"PAR1");
        b
    }

    #[test]
    fn a_footer_that_fits_passes() {
        // field 1 i32 = 1; field 2 list<i32> of 2; field 5 string "ab"; stop
        let footer = [
            0x15, 0x02, 0x19, 0x25, 0x02, 0x04, 0x38, 0x02, b'a', b'b', 0x00,
        ];
        assert_eq!(check(&file(&footer)), Ok(()));
    }

    #[test]
    fn a_list_longer_than_its_bytes_is_refused() {
        // field 5, a list of structs claiming 2·10⁸ elements (varint 0x80 0x84 0xaf 0x5f)
        let footer = [0x59, 0xfc, 0x80, 0x84, 0xaf, 0x5f, 0x00, 0x00];
        let e = check(&file(&footer)).unwrap_err();
        assert!(e.contains("list of 200000000 elements"), "{e}");
    }

    #[test]
    fn a_footer_longer_than_the_file_is_refused() {
        let mut b = file(&[0x00]);
        let n = b.len();
        b[n - 8] = 200;
        assert!(check(&b).unwrap_err().contains("footer claims 200 bytes"));
    }

    #[test]
    fn deep_nesting_is_refused_without_recursing_further() {
        let footer = vec![0x1c; 100_000];
        assert!(check(&file(&footer)).unwrap_err().contains("nested deeper"));
    }
}
