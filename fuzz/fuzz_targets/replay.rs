//! Arbitrary bytes as a recording: open it and do everything the readers do. Errors are
//! expected; a panic, an abort or an allocation beyond the input's size is a finding.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = softjam_record::read_everything(data.to_vec());
});
