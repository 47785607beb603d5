//! The live mirror of `softjam-sim run`: an observer that hands frames and diagnostics to its
//! own thread through a bounded queue, so the simulation never waits for the viewer. When the
//! queue is full a frame is left out of the viewer (said once); the MCAP recording is a separate
//! observer and always gets every frame.

use super::{scene, Colouring, Target};
use anyhow::Result;
use softjam_core::{Diagnostics, Frame, Observer, ObserverError};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Frames in flight: enough to ride out one slow frame, few enough to bound memory at N = 10⁶.
const QUEUE: usize = 4;
/// Diagnostics rows sent to the viewer thread together.
const BATCH: usize = 1024;

enum Msg<const D: usize> {
    Rows(Vec<Diagnostics>),
    Frame(Arc<Frame<D>>),
}

pub struct Mirror<const D: usize> {
    tx: Option<SyncSender<Msg<D>>>,
    pending: Vec<Diagnostics>,
    sent: u64,
    dropped: u64,
    quiet: bool,
    worker: Option<JoinHandle<Result<()>>>,
}

impl<const D: usize> Mirror<D> {
    pub fn start(
        target: &Target,
        box_side: f64,
        radii: &[f64],
        by: Colouring,
        quiet: bool,
    ) -> Result<Self> {
        let rec = scene::open(target, "softjam")?;
        scene::static_scene::<D>(&rec, box_side, radii)?;
        let (tx, rx) = sync_channel::<Msg<D>>(QUEUE);
        let worker = std::thread::Builder::new()
            .name("rerun-mirror".into())
            .spawn(move || -> Result<()> {
                for m in rx {
                    match m {
                        Msg::Rows(rows) => scene::diagnostics(&rec, &rows)?,
                        Msg::Frame(f) => scene::frame(&rec, &f, by)?,
                    }
                }
                rec.flush_with_timeout(std::time::Duration::from_secs(60))?;
                Ok(())
            })?;
        Ok(Self {
            tx: Some(tx),
            pending: Vec::with_capacity(BATCH),
            sent: 0,
            dropped: 0,
            quiet,
            worker: Some(worker),
        })
    }

    /// The viewer thread has stopped: say why once, and go on without it.
    fn lost(&mut self) {
        self.tx = None;
        if let Some(w) = self.worker.take() {
            let why = match w.join() {
                Ok(Err(e)) => format!("{e:#}"),
                Ok(Ok(())) => "it closed".into(),
                Err(_) => "its thread panicked".into(),
            };
            eprintln!(
                "softjam-sim: the Rerun mirror stopped ({why}); the run and its recording go on"
            );
        }
    }

    fn try_send_rows(&mut self) {
        let Some(tx) = &self.tx else { return };
        let rows = std::mem::replace(&mut self.pending, Vec::with_capacity(BATCH));
        match tx.try_send(Msg::Rows(rows)) {
            Ok(()) => {}
            // Rows are small and are never dropped: keep them for the next try.
            Err(TrySendError::Full(Msg::Rows(rows))) => self.pending = rows,
            Err(TrySendError::Full(_)) => {}
            Err(TrySendError::Disconnected(_)) => self.lost(),
        }
    }

    /// Sends what is left, waits for the viewer thread, and reports how many frames it showed.
    pub fn finish(mut self) -> Result<()> {
        if let Some(tx) = self.tx.take() {
            let rows = std::mem::take(&mut self.pending);
            if tx.send(Msg::Rows(rows)).is_err() {
                self.tx = Some(tx);
                self.lost();
                return Ok(());
            }
        }
        if let Some(w) = self.worker.take() {
            match w.join() {
                Ok(r) => r?,
                Err(_) => anyhow::bail!("the Rerun mirror's thread panicked"),
            }
        }
        if self.dropped > 0 && !self.quiet {
            eprintln!(
                "softjam-sim: the viewer showed {} of {} frames (the recording has all of them)",
                self.sent,
                self.sent + self.dropped
            );
        }
        Ok(())
    }
}

impl<const D: usize> Observer<D> for Mirror<D> {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        self.pending.push(*d);
        if self.pending.len() >= BATCH {
            self.try_send_rows();
        }
        Ok(())
    }

    fn frame(&mut self, f: &Arc<Frame<D>>) -> Result<(), ObserverError> {
        // The rows up to this frame first, so the series are never behind the points.
        if !self.pending.is_empty() {
            self.try_send_rows();
        }
        let Some(tx) = &self.tx else { return Ok(()) };
        match tx.try_send(Msg::Frame(f.clone())) {
            Ok(()) => self.sent += 1,
            Err(TrySendError::Full(_)) => {
                if self.dropped == 0 && !self.quiet {
                    eprintln!(
                        "softjam-sim: the viewer falls behind; it is shown fewer frames from t = {:.4e} on (the MCAP recording keeps every frame)",
                        f.t
                    );
                }
                self.dropped += 1;
            }
            Err(TrySendError::Disconnected(_)) => self.lost(),
        }
        Ok(())
    }
}
