//! A writer that refuses every operation after its first error, so nothing (not even the
//! summary that `mcap::Writer` tries to write when dropped) lands after a failure.

use std::io::{self, Seek, SeekFrom, Write};
use std::sync::{Arc, Mutex};

pub struct FailStop<W> {
    inner: W,
    failed: Arc<Mutex<Option<String>>>,
}

impl<W> FailStop<W> {
    pub fn new(inner: W) -> (Self, Arc<Mutex<Option<String>>>) {
        let failed = Arc::new(Mutex::new(None));
        (
            Self {
                inner,
                failed: failed.clone(),
            },
            failed,
        )
    }

    pub fn get_mut(&mut self) -> &mut W {
        &mut self.inner
    }

    fn check(&self) -> io::Result<()> {
        match self.failed.lock().map(|g| g.clone()) {
            Ok(None) => Ok(()),
            Ok(Some(e)) => Err(io::Error::other(format!(
                "writer stopped after an earlier error: {e}"
            ))),
            Err(_) => Err(io::Error::other("writer state poisoned")),
        }
    }

    fn note<T>(&self, r: io::Result<T>) -> io::Result<T> {
        if let Err(e) = &r {
            if let Ok(mut g) = self.failed.lock() {
                g.get_or_insert_with(|| e.to_string());
            }
        }
        r
    }
}

impl<W: Write> Write for FailStop<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.check()?;
        let r = self.inner.write(buf);
        self.note(r)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.check()?;
        let r = self.inner.flush();
        self.note(r)
    }
}

impl<W: Seek> Seek for FailStop<W> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.check()?;
        let r = self.inner.seek(pos);
        self.note(r)
    }
}
