//! A progress bar in simulated time on a log scale, with an ETA and the current v_rms.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use softjam_sim::{Diagnostics, Observer, ObserverError};

const TICKS: u64 = 1000;
/// Times below this count as the start of the log axis.
const T0: f64 = 0.01;

pub struct Progress {
    bar: ProgressBar,
    t_end: f64,
}

impl Progress {
    pub fn new(t_end: f64, quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::with_draw_target(Some(TICKS), ProgressDrawTarget::stderr())
        };
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{bar:30}] t = {msg} (log time) ETA {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        Self { bar, t_end }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

fn log_position(t: f64, t_end: f64) -> u64 {
    let p = (1.0 + t / T0).ln() / (1.0 + t_end / T0).ln();
    (p.clamp(0.0, 1.0) * TICKS as f64) as u64
}

impl<const D: usize> Observer<D> for Progress {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        if d.step % 16 == 0 {
            self.bar.set_position(log_position(d.t, self.t_end));
            self.bar.set_message(format!(
                "{:.4e} / {:.3e}, step {}, v_rms = {:.3e}",
                d.t, self.t_end, d.step, d.v_rms
            ));
        }
        Ok(())
    }
}
