//! How the binaries print an error: the context chain joined by ": ", as `{:#}` does, but
//! without a cause that the message above it already quotes (the library errors name their
//! source in their own text, and also return it from `source()` so callers can match on it).

pub fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if out.contains(&s) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&s);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Io {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_quoted_cause_is_printed_once_and_a_new_one_is_kept() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::from(Io {
            path: "x.mcap".into(),
            source: io,
        })
        .context("resume");
        assert_eq!(error_chain(&e), "resume: cannot read x.mcap: no such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&e), "outer: inner");
    }
}

/// Ends the process with a message (exit status 2, as for any error) when this CPU lacks an
/// instruction-set extension the build uses; the first call of each binary's main, before any
/// code of this workspace that may use them.
pub fn exit_if_unsupported_cpu(binary: &str) {
    if let Err(e) = softjam_core::cpu::check() {
        eprintln!("{binary}: error: {e}");
        std::process::exit(2);
    }
}
