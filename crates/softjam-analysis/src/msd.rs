//! The aging MSD ⟨Δr²⟩(t_w, t_w + Δt) on unwrapped positions for a list of waiting times, its
//! local exponent ν and the collapse variable Δt·√⟨v²⟩(t_w). Accumulate frames in time
//! order, then `finish`: an unfinished result cannot be read.

use softjam_core::{Frame, Vector};

#[derive(Clone, Debug, PartialEq)]
pub struct MsdRow {
    pub t_w: f64,
    pub dt: f64,
    pub msd: f64,
    /// Δt·√⟨v²⟩(t_w).
    pub collapse: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NuRow {
    pub t_w: f64,
    /// √(Δt_k Δt_{k+1}).
    pub dt: f64,
    pub nu: f64,
}

/// Where ν(Δt) first falls through 1 at one waiting time.
#[derive(Clone, Debug, PartialEq)]
pub struct CrossingRow {
    pub t_w: f64,
    /// ν at the shortest lag, and that lag (ν already below 1 there leaves no crossing).
    pub nu_first: f64,
    pub dt_first: f64,
    /// The lag of the crossing ([`nu_crossing`]); NaN when no two lags bracket it.
    pub dt_cross: f64,
}

/// The lag at which ν(Δt) first falls through 1, interpolated linearly in log Δt between the
/// two lags that bracket it (the first sample below 1 alone would round every run to the
/// frame spacing, and seeds to one value); NaN when no pair of lags brackets it.
pub fn nu_crossing(curve: &[(f64, f64)]) -> f64 {
    curve
        .windows(2)
        .find(|w| w[0].1 >= 1.0 && w[1].1 < 1.0 && w[0].0 > 0.0 && w[1].0 > 0.0)
        .map_or(f64::NAN, |w| {
            let (x0, x1) = (w[0].0.log10(), w[1].0.log10());
            let f = (w[0].1 - 1.0) / (w[0].1 - w[1].1);
            10f64.powf(x0 + f * (x1 - x0))
        })
}

/// One [`CrossingRow`] per waiting time of `nu` (rows sorted by t_w, then lag, as
/// [`AgingMsd::finish`] gives them).
pub fn crossings(nu: &[NuRow]) -> Vec<CrossingRow> {
    nu.chunk_by(|a, b| a.t_w == b.t_w)
        .map(|g| {
            let curve: Vec<(f64, f64)> = g.iter().map(|r| (r.dt, r.nu)).collect();
            CrossingRow {
                t_w: g[0].t_w,
                nu_first: g[0].nu,
                dt_first: g[0].dt,
                dt_cross: nu_crossing(&curve),
            }
        })
        .collect()
}

pub struct AgingMsd<const D: usize> {
    waiting: Vec<f64>,
    refs: Vec<Option<(Vec<Vector<D>>, f64)>>,
    rows: Vec<MsdRow>,
}

impl<const D: usize> AgingMsd<D> {
    /// Waiting times must be frame times of the recording.
    pub fn new(mut waiting: Vec<f64>) -> Self {
        waiting.sort_by(f64::total_cmp);
        waiting.dedup();
        let refs = vec![None; waiting.len()];
        Self {
            waiting,
            refs,
            rows: Vec::new(),
        }
    }

    pub fn accumulate(&mut self, f: &Frame<D>) {
        let unwrapped: Vec<Vector<D>> = (0..f.len()).map(|i| f.unwrapped(i)).collect();
        for (k, &tw) in self.waiting.iter().enumerate() {
            if f.t == tw {
                let v2 = f
                    .velocities
                    .iter()
                    .map(|v| softjam_core::dot(v, v))
                    .sum::<f64>()
                    / f.len() as f64;
                self.refs[k] = Some((unwrapped.clone(), v2));
            } else if let Some((r0, v2)) = &self.refs[k] {
                if f.t > tw {
                    let msd = unwrapped
                        .iter()
                        .zip(r0)
                        .map(|(a, b)| {
                            let mut s = 0.0;
                            for x in 0..D {
                                s += (a[x] - b[x]).powi(2);
                            }
                            s
                        })
                        .sum::<f64>()
                        / f.len() as f64;
                    let dt = f.t - tw;
                    self.rows.push(MsdRow {
                        t_w: tw,
                        dt,
                        msd,
                        collapse: dt * v2.sqrt(),
                    });
                }
            }
        }
    }

    /// Waiting times that matched no frame.
    pub fn missing(&self) -> Vec<f64> {
        self.waiting
            .iter()
            .zip(&self.refs)
            .filter(|(_, r)| r.is_none())
            .map(|(t, _)| *t)
            .collect()
    }

    pub fn finish(self) -> (Vec<MsdRow>, Vec<NuRow>) {
        let mut rows = self.rows;
        rows.sort_by(|a, b| a.t_w.total_cmp(&b.t_w).then(a.dt.total_cmp(&b.dt)));
        let nu = rows
            .windows(2)
            .filter(|w| w[0].t_w == w[1].t_w && w[0].msd > 0.0 && w[1].msd > 0.0)
            .map(|w| NuRow {
                t_w: w[0].t_w,
                dt: (w[0].dt * w[1].dt).sqrt(),
                nu: (w[1].msd / w[0].msd).ln() / (w[1].dt / w[0].dt).ln(),
            })
            .collect();
        (rows, nu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nu_crossing_interpolates_in_log_lag() {
        // ν = 1.5 at Δt = 10 and 0.5 at Δt = 1000: halfway in log Δt is 100.
        let c = [(1.0, 1.8), (10.0, 1.5), (1000.0, 0.5), (1e4, 0.3)];
        assert!((nu_crossing(&c) - 100.0).abs() < 1e-9);
        assert!(nu_crossing(&[(1.0, 0.9), (10.0, 0.5)]).is_nan());
        assert!(nu_crossing(&[(1.0, 1.9), (10.0, 1.5)]).is_nan());
    }

    #[test]
    fn crossings_are_per_waiting_time() {
        let row = |t_w, dt, nu| NuRow { t_w, dt, nu };
        let nu = [
            row(1.0, 1.0, 1.5),
            row(1.0, 100.0, 0.5),
            row(10.0, 10.0, 0.8),
            row(10.0, 100.0, 0.6),
        ];
        let c = crossings(&nu);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].t_w, c[0].nu_first, c[0].dt_first), (1.0, 1.5, 1.0));
        assert!((c[0].dt_cross - 10.0).abs() < 1e-9);
        assert_eq!((c[1].t_w, c[1].nu_first, c[1].dt_first), (10.0, 0.8, 10.0));
        assert!(c[1].dt_cross.is_nan());
    }
}
