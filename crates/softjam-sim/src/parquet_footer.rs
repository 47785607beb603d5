//! A bounded walk over a Parquet file's metadata before Polars reads it.
//!
//! Polars' reader (polars-parquet 0.55) trusts the counts it reads: its footer decoder sizes
//! each Thrift list from its header with `Vec::with_capacity(n)` before reading an element (a
//! corrupt footer that claims 2·10⁸ key-value pairs asks for 10 GB), and a page whose header
//! gives a negative `num_values` has it cast to `usize` for a bitmap's capacity (an abort).
//! It also reads each field and list element it knows as the type it expects, whatever type
//! the bytes declare: a footer whose list of row groups declares integers would be walked
//! here as integers and read there as row groups whose pages were never checked (a negative
//! value count again: a 2^61-byte bitmap). All three were found by the `init_parquet` fuzz
//! target. This walks the footer and every page header as generic Thrift, requires the types
//! that Polars expects of the fields and lists it reads, checks each list, map and string
//! against the bytes that follow it (every element takes at least one), and checks the row
//! and value counts and page sizes that Polars allocates by: not negative, and bounded by the
//! file's own size. A valid table passes unchanged to Polars.

/// Nesting deeper than this is refused: Parquet's own footer nests about six structs deep.
const MAX_DEPTH: usize = 32;

/// Rows allowed beyond 64 per byte of the file: a table that compresses better than that is
/// refused above this many rows (a 1000 × 1000 lattice written by Polars is 31 rows a byte).
/// Polars allocates about 8 bytes a row for a column, so its buffers stay near the file's size.
const FREE_ROWS: i64 = 1 << 20;

/// A page may decompress to this many bytes beyond 16 a row of its row group.
const FREE_PAGE_BYTES: i64 = 1 << 24;

/// `Err` says what is wrong with the metadata of `bytes`, a whole Parquet file.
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
    let data_end = n - 8 - len;
    let max_rows = FREE_ROWS + 64 * n as i64;
    let mut groups: Vec<Group> = Vec::new();
    let mut file_rows = None;
    walk(&bytes[data_end..n - 8], footer_type, |path, v| {
        match (path, v) {
            ([3], Some(v)) => file_rows = Some(v),
            ([4], None) => groups.push(Group::default()),
            ([4, 3], Some(v)) => last(&mut groups)?.rows = v,
            ([4, 1], None) => last(&mut groups)?.columns.push(Column::default()),
            ([4, 1, 3, f], Some(v)) => {
                let c = last(&mut last(&mut groups)?.columns)?;
                match f {
                    5 => c.values = v,
                    7 => c.compressed = v,
                    9 => c.data_page = Some(v),
                    11 => c.dictionary_page = Some(v),
                    _ => {}
                }
            }
            _ => {}
        }
        Ok(())
    })
    .map_err(|e| format!("corrupt Parquet footer: {e}"))?;
    let rows = file_rows.ok_or("corrupt Parquet footer: no row count")?;
    counted("the file's row count", rows, max_rows)?;
    for (g, group) in groups.iter().enumerate() {
        let at = |what: &str| format!("row group {g}: {what}");
        counted(&at("row count"), group.rows, rows)?;
        for (k, c) in group.columns.iter().enumerate() {
            let at = |what: &str| at(&format!("column {k}: {what}"));
            counted(&at("value count"), c.values, max_rows)?;
            let start = match (c.dictionary_page, c.data_page) {
                (Some(d), _) if d > 0 => d,
                (_, Some(p)) => p,
                _ => continue, // no pages to read: Polars asks for none
            };
            let end = start.checked_add(c.compressed);
            match end {
                Some(end) if start >= 4 && c.compressed >= 0 && end <= data_end as i64 => {
                    pages(&bytes[start as usize..end as usize], group.rows)
                        .map_err(|e| at(&format!("corrupt page at byte {start}: {e}")))?;
                }
                _ => {
                    return Err(at(&format!(
                        "its pages (from byte {start}, {} bytes) lie outside the data ({data_end} bytes)",
                        c.compressed
                    )))
                }
            }
        }
    }
    Ok(())
}

#[derive(Default)]
struct Group {
    rows: i64,
    columns: Vec<Column>,
}

#[derive(Default)]
struct Column {
    values: i64,
    compressed: i64,
    data_page: Option<i64>,
    dictionary_page: Option<i64>,
}

fn last<T>(v: &mut [T]) -> Result<&mut T, String> {
    v.last_mut()
        .ok_or_else(|| "a field outside its struct".to_string())
}

fn counted(what: &str, v: i64, max: i64) -> Result<(), String> {
    if !(0..=max).contains(&v) {
        return Err(format!("{what} {v} is outside 0..={max}"));
    }
    Ok(())
}

/// The page headers of one column chunk, each followed by its compressed bytes.
fn pages(chunk: &[u8], rows: i64) -> Result<(), String> {
    let mut at = 0;
    while at < chunk.len() {
        let (mut plain, mut packed, mut values) = (0, 0, Vec::new());
        let used = walk(&chunk[at..], page_type, |path, v| {
            match (path, v) {
                ([2], Some(v)) => plain = v,
                ([3], Some(v)) => packed = v,
                // num_values of a data page, a dictionary page, a data page v2; its num_rows
                ([5, 1] | [7, 1] | [8, 1] | [8, 3], Some(v)) => values.push(v),
                _ => {}
            }
            Ok(())
        })?;
        for v in values {
            counted("a page's value count", v, rows)?;
        }
        counted("a page's size", plain, FREE_PAGE_BYTES + 16 * rows)?;
        counted(
            "a page's compressed size",
            packed,
            (chunk.len() - at - used) as i64,
        )?;
        at += used + packed as usize;
    }
    Ok(())
}

/// Walks one Thrift compact struct at the start of `buf`, calling `visit` with the field-id
/// path of every integer field (and its value) and of every struct as it begins (`None`);
/// returns the bytes it took.
fn walk(
    buf: &[u8],
    types: Types,
    mut visit: impl FnMut(&[i16], Option<i64>) -> Result<(), String>,
) -> Result<usize, String> {
    let mut w = Walk {
        buf,
        at: 0,
        path: Vec::new(),
        types,
        visit: &mut visit,
    };
    w.value(STRUCT, 0, None)?;
    Ok(w.at)
}

const STRUCT: u8 = 12;

/// What Polars reads field `id` of the struct at `path` as, where it reads it.
type Types = fn(&[i16], i16) -> Option<Want>;

/// A field's compact type and, for a list, its elements' type: Polars reads both as it
/// expects them whatever the bytes declare, so a file that declares others is read
/// differently there than here.
#[derive(Clone, Copy)]
struct Want {
    t: u8,
    of: Option<u8>,
}

const fn is(t: u8) -> Option<Want> {
    Some(Want { t, of: None })
}

const fn list_of(e: u8) -> Option<Want> {
    Some(Want {
        t: LIST,
        of: Some(e),
    })
}

/// Whether a value declared `got` is read alike when `want` is expected (the two booleans
/// are one type).
fn same(want: u8, got: u8) -> bool {
    want == got || (want <= 2 && got <= 2)
}

const BOOL: u8 = 1;
const BYTE: u8 = 3;
const I16: u8 = 4;
const I32: u8 = 5;
const I64: u8 = 6;
const BINARY: u8 = 8;
const LIST: u8 = 9;

/// FileMetaData and what it holds (parquet.thrift), as far as polars-parquet 0.55's footer
/// decoder (`handwritten_thrift/file_metadata_thrift.rs`) reads it; other fields it skips by
/// their declared type, as the walk does.
fn footer_type(path: &[i16], id: i16) -> Option<Want> {
    match (path, id) {
        // FileMetaData
        ([], 1) => is(I32),
        ([], 2 | 4 | 5 | 7) => list_of(STRUCT),
        ([], 3) => is(I64),
        ([], 6) => is(BINARY),
        // SchemaElement
        ([2], 1..=3 | 5..=9) => is(I32),
        ([2], 4) => is(BINARY),
        ([2], 10) => is(STRUCT),
        // LogicalType (a union of structs), DecimalType, TimeType and TimestampType (with
        // their TimeUnit union), IntType
        ([2, 10], 1..=8 | 10..=15) => is(STRUCT),
        ([2, 10, 5], 1 | 2) => is(I32),
        ([2, 10, 7 | 8], 1) => is(BOOL),
        ([2, 10, 7 | 8], 2) => is(STRUCT),
        ([2, 10, 7 | 8, 2], 1..=3) => is(STRUCT),
        ([2, 10, 10], 1) => is(BYTE),
        ([2, 10, 10], 2) => is(BOOL),
        // RowGroup
        ([4], 1 | 4) => list_of(STRUCT),
        ([4], 2 | 3 | 5 | 6) => is(I64),
        ([4], 7) => is(I16),
        // SortingColumn
        ([4, 4], 1) => is(I32),
        ([4, 4], 2 | 3) => is(BOOL),
        // ColumnChunk
        ([4, 1], 1) => is(BINARY),
        ([4, 1], 2 | 4 | 6) => is(I64),
        ([4, 1], 3) => is(STRUCT),
        ([4, 1], 5 | 7) => is(I32),
        // ColumnMetaData
        ([4, 1, 3], 1 | 4 | 15) => is(I32),
        ([4, 1, 3], 2) => list_of(I32),
        ([4, 1, 3], 3) => list_of(BINARY),
        ([4, 1, 3], 5..=7 | 9..=11 | 14) => is(I64),
        ([4, 1, 3], 12) => is(STRUCT),
        // Statistics
        ([4, 1, 3, 12], 1 | 2 | 5 | 6) => is(BINARY),
        ([4, 1, 3, 12], 3 | 4) => is(I64),
        ([4, 1, 3, 12], 7 | 8) => is(BOOL),
        // KeyValue
        ([5], 1 | 2) => is(BINARY),
        // ColumnOrder (a union of empty structs)
        ([7], 1 | 2) => is(STRUCT),
        _ => None,
    }
}

/// PageHeader and its page kinds, as polars-parquet-format 0.1 reads them.
fn page_type(path: &[i16], id: i16) -> Option<Want> {
    match (path, id) {
        ([], 1..=4) => is(I32),
        ([], 5..=8) => is(STRUCT),
        // DataPageHeader
        ([5], 1..=4) => is(I32),
        ([5], 5) => is(STRUCT),
        // DictionaryPageHeader
        ([7], 1 | 2) => is(I32),
        ([7], 3) => is(BOOL),
        // DataPageHeaderV2
        ([8], 1..=6) => is(I32),
        ([8], 7) => is(BOOL),
        ([8], 8) => is(STRUCT),
        // Statistics of a v1 or v2 data page
        ([5, 5] | [8, 8], 1 | 2 | 5 | 6) => is(BINARY),
        ([5, 5] | [8, 8], 3 | 4) => is(I64),
        ([5, 5] | [8, 8], 7 | 8) => is(BOOL),
        _ => None,
    }
}

type Visit<'v> = &'v mut dyn FnMut(&[i16], Option<i64>) -> Result<(), String>;

struct Walk<'a, 'v> {
    buf: &'a [u8],
    at: usize,
    path: Vec<i16>,
    types: Types,
    visit: Visit<'v>,
}

impl Walk<'_, '_> {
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

    /// A zigzag varint, as Thrift's compact protocol writes i16, i32 and i64.
    fn int(&mut self) -> Result<i64, String> {
        let u = self.varint()?;
        Ok((u >> 1) as i64 ^ -((u & 1) as i64))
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

    /// An element of a list, set or map: a boolean takes a byte there.
    fn element(&mut self, t: u8, depth: usize) -> Result<(), String> {
        if t == 1 || t == 2 {
            return self.skip(1);
        }
        self.value(t, depth + 1, None)
    }

    /// One value of compact type `t` (a struct's field type or a container's element type);
    /// `of`, the element type that a list must declare.
    fn value(&mut self, t: u8, depth: usize, of: Option<u8>) -> Result<(), String> {
        if depth > MAX_DEPTH {
            return Err(format!(
                "nested deeper than {MAX_DEPTH} at byte {}",
                self.at
            ));
        }
        match t {
            // Booleans: in a struct the value is in the field header.
            1 | 2 => Ok(()),
            3 => self.skip(1),
            4..=6 => {
                let v = self.int()?;
                (self.visit)(&self.path, Some(v))
            }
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
                let got = h & 0x0f;
                if let Some(want) = of.filter(|&want| !same(want, got)) {
                    let id = self.path.last().copied().unwrap_or(0);
                    return Err(format!(
                        "field {id}, a list at byte {}, holds Thrift type {got}, not {want}",
                        self.at - 1
                    ));
                }
                let n = self.count(n, "list")?;
                for _ in 0..n {
                    self.element(h & 0x0f, depth)?;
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
                    self.element(kv >> 4, depth)?;
                    self.element(kv & 0x0f, depth)?;
                }
                Ok(())
            }
            STRUCT => {
                (self.visit)(&self.path, None)?;
                let mut id: i16 = 0;
                loop {
                    let h = self.byte()?;
                    let ft = h & 0x0f;
                    if ft == 0 {
                        return Ok(());
                    }
                    id = match h >> 4 {
                        0 => self.int()? as i16, // an id that does not fit the delta
                        d => id.wrapping_add(i16::from(d)),
                    };
                    let want = (self.types)(&self.path, id);
                    if let Some(w) = want.filter(|w| !same(w.t, ft)) {
                        return Err(format!(
                            "field {id} at byte {} has Thrift type {ft}, not {}",
                            self.at, w.t
                        ));
                    }
                    self.path.push(id);
                    let r = self.value(ft, depth + 1, want.and_then(|w| w.of));
                    self.path.pop();
                    r?;
                }
            }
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
        // field 1 i32 = 1; field 2 a list of two empty structs; field 3 i64 = 2 rows; field
        // 6 string "ab"
        let footer = [
            0x15, 0x02, 0x19, 0x2c, 0x00, 0x00, 0x16, 0x04, 0x38, 0x02, b'a', b'b', 0x00,
        ];
        assert_eq!(check(&file(&footer)), Ok(()));
    }

    #[test]
    fn a_known_field_of_another_type_is_refused() {
        // num_rows (field 3) declared a boolean: Polars would read the next bytes as a varint.
        let e = check(&file(&[0x31, 0x04, 0x00])).unwrap_err();
        assert!(
            e.contains("field 3 at byte 1 has Thrift type 1, not 6"),
            "{e}"
        );
    }

    #[test]
    fn a_negative_row_count_is_refused() {
        // field 3 i64 = -1 (zigzag 1)
        let e = check(&file(&[0x36, 0x01, 0x00])).unwrap_err();
        assert!(e.contains("row count -1 is outside"), "{e}");
    }

    #[test]
    fn a_page_claiming_more_values_than_rows_is_refused() {
        // A data page at byte 4: header {type 0, sizes 0 and 0, data_page_header {num_values 9}}.
        let page = [
            0x15, 0x00, 0x15, 0x00, 0x15, 0x00, 0x2c, 0x15, 0x12, 0x00, 0x00,
        ];
        // num_rows 2; row_groups [{columns [{meta_data {num_values 2, total_compressed_size
        // = the page's bytes, data_page_offset 4}}], num_rows 2}]
        let footer = [
            0x36, 0x04, 0x19, 0x1c, 0x19, 0x1c, 0x3c, 0x56, 0x04, 0x26, 22, 0x26, 0x08, 0x00, 0x00,
            0x26, 0x04, 0x00, 0x00,
        ];
        let mut b = b"PAR1".to_vec();
        b.extend_from_slice(&page);
        b.extend_from_slice(&footer);
        b.extend_from_slice(&(footer.len() as u32).to_le_bytes());
        b.extend_from_slice(b"PAR1");
        let e = check(&b).unwrap_err();
        assert!(e.contains("a page's value count 9 is outside 0..=2"), "{e}");
        // The same page with 2 values passes.
        b[12] = 0x04;
        assert_eq!(check(&b), Ok(()));
    }

    #[test]
    fn a_list_of_another_element_type_is_refused() {
        // field 4 (row_groups), a list of one element declared i64 where Polars reads structs
        let footer = [0x36, 0x04, 0x19, 0x16, 0x19, 0x00];
        let e = check(&file(&footer)).unwrap_err();
        assert!(
            e.contains("field 4, a list at byte 3, holds Thrift type 6, not 12"),
            "{e}"
        );
        // The same list declared as structs (one empty row group) is walked into.
        let footer = [0x36, 0x04, 0x19, 0x1c, 0x00, 0x00];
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
        // field 20 (long form, zigzag 40), a struct, in a struct, ...
        let footer = [0x0c, 0x28].repeat(50_000);
        assert!(check(&file(&footer)).unwrap_err().contains("nested deeper"));
    }
}
