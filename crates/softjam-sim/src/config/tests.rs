use super::*;

/// A configuration TOML cannot hold (an init path that is not UTF-8) is an error, not a
/// comment that would stand in for the configuration in the header and the cache key.
#[cfg(unix)]
#[test]
fn an_unwritable_configuration_is_an_error() {
    use std::os::unix::ffi::OsStrExt;
    let mut c = RunConfig::default();
    c.init.kind = InitKind::File;
    c.init.path = Some(std::ffi::OsStr::from_bytes(b"init-\xff.csv").into());
    let e = c.to_toml().expect_err("not UTF-8");
    assert!(matches!(e, ConfigError::Unwritable(_)), "{e}");
    assert!(c.validate().is_err());
}

#[test]
fn record_formats_are_typed_and_written_as_before() {
    let c = RunConfig::from_toml(
        "version = 1\n[record]\ncompression = \"lz4\"\nvelocities = \"f32\"\n",
    )
    .expect("parses");
    assert_eq!(c.record.compression, ChunkCompression::Lz4);
    assert_eq!(c.record.velocities, VelocityPrecision::F32);
    // The same text as when these were strings, so headers and run keys are unchanged.
    let text = c.to_toml().expect("writable");
    assert!(text.contains("compression = \"lz4\""), "{text}");
    assert!(text.contains("velocities = \"f32\""), "{text}");
    let e = RunConfig::from_toml("version = 1\n[record]\ncompression = \"gzip\"\n")
        .expect_err("unknown compression")
        .to_string();
    assert!(
        e.contains("compression") && e.contains("`zstd`, `lz4`"),
        "{e}"
    );
}

#[test]
fn defaults_validate_and_round_trip() {
    let c = RunConfig::default();
    let back = RunConfig::from_toml(&c.to_toml().expect("writable")).expect("own output parses");
    assert_eq!(back, c);
    assert!(c.validate().is_ok());
}

#[test]
fn sections_take_defaults_for_missing_keys() {
    let c = RunConfig::from_toml(
        "version = 1\n[init]\nkind = \"thermal-swell\"\n[frames]\nper_decade = 2\n",
    )
    .expect("parses");
    assert_eq!(c.init.phi0, 0.5);
    assert_eq!(c.frames.t_min, 1.0);
    assert!(RunConfig::from_toml("[init]\nknd = 1").is_err());
}

#[test]
fn unknown_keys_and_bad_values_are_named() {
    let e = RunConfig::from_toml("version = 1\nnn = 4").expect_err("unknown key");
    assert!(e.to_string().contains("nn"), "{e}");
    let bad = |f: fn(&mut RunConfig), field: &str| {
        let mut c = RunConfig::default();
        f(&mut c);
        let e = c.validate().expect_err(field);
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    };
    bad(|c| c.n = 3, "n");
    bad(|c| c.n = 0, "n");
    bad(|c| c.phi = 0.0, "phi");
    bad(|c| c.phi = -1.0, "phi");
    bad(|c| c.dim = 4, "dim");
    bad(|c| c.a = 0.0, "a");
    bad(|c| c.t_end = 0.0, "t_end");
    bad(|c| c.version = 2, "version");
    bad(|c| c.dt_max = Cap::Value(-1.0), "dt_max");
    bad(|c| c.rkc.tol = Some(0.0), "rkc.tol");
    bad(|c| c.temperature = -1.0, "temperature");
    bad(|c| c.temperature = 1e-4, "temperature");
    bad(
        |c| {
            c.temperature = 1e-4;
            c.dt = Some(0.05);
            c.integrator = IntegratorKind::Rkc;
        },
        "temperature",
    );
    bad(|c| c.rkc.max_stages = 1, "rkc.max_stages");
    bad(
        |c| {
            c.integrator = IntegratorKind::Rkc;
            c.dt = Some(0.1);
        },
        "dt",
    );
    let c = RunConfig::from_toml("integrator = \"rkc\"\n[rkc]\ntol = 1e-4\nnorm = \"max\"")
        .expect("rkc parses");
    let p = c.validate().expect("valid");
    assert_eq!(p.rkc.map(|r| (r.tol, r.norm)), Some((1e-4, ErrorNorm::Max)));
    assert!(RunConfig::from_toml("integrator = \"rk4\"").is_err());
    assert!(RunConfig::from_toml("[rkc]\ntoll = 1").is_err());
    assert_eq!(Cap::parse("none"), Ok(Cap::Word(CapWord::None)));
    let c = RunConfig::from_toml("dt_max = \"none\"").expect("none parses");
    assert_eq!(
        c.validate().map(|p| p.time_step),
        Ok(TimeStep::Adaptive { a: 0.02, cap: None })
    );
}
