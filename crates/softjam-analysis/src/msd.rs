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
