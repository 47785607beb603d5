//! Arbitrary bytes as an initial-condition CSV table, read for d = 2 and d = 3.
#![no_main]
use libfuzzer_sys::fuzz_target;
use softjam_sim::init::csv_table;

fuzz_target!(|data: &[u8]| {
    let _ = csv_table::<2>(data, "fuzz.csv");
    let _ = csv_table::<3>(data, "fuzz.csv");
});
