//! Arbitrary text as a run file: parsed, written back and parsed again to the same
//! configuration, and validated. Errors are expected; panics are findings.
#![no_main]
use libfuzzer_sys::fuzz_target;
use softjam_sim::RunConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(c) = RunConfig::from_toml(text) else {
        return;
    };
    if let Ok(again) = c.to_toml() {
        let back = RunConfig::from_toml(&again).expect("a configuration's own TOML parses");
        assert_eq!(format!("{back:?}"), format!("{c:?}"));
    }
    let _ = c.validate();
});
