//! Arbitrary text as a pipeline file with `--set` overrides: the bytes up to the first NUL are
//! the file, each NUL-separated piece after it one `--set key=value`. Parsed, planned, and its
//! artefacts listed. Errors are expected; panics are findings.
#![no_main]
use libfuzzer_sys::fuzz_target;
use softjam_pipeline::plan::Pipeline;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut parts = text.split('\0');
    let file = parts.next().unwrap_or("");
    let sets: Vec<String> = parts.map(str::to_string).collect();
    let Ok(p) = Pipeline::from_toml_with(file, &sets) else {
        return;
    };
    if let Ok(plan) = p.plan() {
        let _ = plan.artefacts();
        let _ = plan.labels();
    }
});
