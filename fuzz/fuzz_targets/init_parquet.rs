//! Arbitrary bytes as an initial-condition Parquet table, read for d = 2 and d = 3. The
//! reader's own panics on corrupt files are caught and become errors (`parquet_table`); any
//! other panic, an abort or an unbounded allocation is a finding.
#![no_main]
use libfuzzer_sys::fuzz_target;
use softjam_sim::init::parquet_table;

fuzz_target!(|data: &[u8]| {
    let _ = parquet_table::<2>(data, "fuzz.parquet");
    let _ = parquet_table::<3>(data, "fuzz.parquet");
});
