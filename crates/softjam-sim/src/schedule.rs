//! The times a run must land on exactly: frame times and t_end.

/// A sorted set of simulated times.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    times: Vec<f64>,
}

impl Schedule {
    pub fn new(mut times: Vec<f64>) -> Self {
        times.retain(|t| t.is_finite() && *t >= 0.0);
        times.sort_by(f64::total_cmp);
        times.dedup();
        Self { times }
    }

    /// `per_decade` times per decade from `t_min` to `t_max`, both included, on the grid
    /// 10^(k / per_decade) so that runs with different ends share their frame times.
    pub fn log_spaced(t_min: f64, t_max: f64, per_decade: u32) -> Vec<f64> {
        if per_decade == 0 || t_min <= 0.0 || t_max < t_min {
            return Vec::new();
        }
        let k = f64::from(per_decade);
        let first = (t_min.log10() * k - 1e-9).ceil() as i64;
        let last = (t_max.log10() * k + 1e-9).floor() as i64;
        (first..=last).map(|j| 10f64.powf(j as f64 / k)).collect()
    }

    pub fn times(&self) -> &[f64] {
        &self.times
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The first scheduled time strictly after t.
    pub fn next_after(&self, t: f64) -> Option<f64> {
        let i = self.times.partition_point(|&s| s <= t);
        self.times.get(i).copied()
    }

    /// Whether a scheduled time lies in (lo, hi].
    pub fn any_in(&self, lo: f64, hi: f64) -> bool {
        self.next_after(lo).is_some_and(|s| s <= hi)
    }

    pub fn contains(&self, t: f64) -> bool {
        self.times.binary_search_by(|s| s.total_cmp(&t)).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_spacing_hits_decades() {
        let t = Schedule::log_spaced(1.0, 1000.0, 4);
        assert_eq!(t.len(), 13);
        assert_eq!(t[0], 1.0);
        assert_eq!(t[4], 10.0);
        assert_eq!(*t.last().unwrap_or(&0.0), 1000.0);
        let s = Schedule::new(vec![3.0, 1.0, 3.0, 2.0]);
        assert_eq!(s.times(), &[1.0, 2.0, 3.0]);
        assert_eq!(s.next_after(1.0), Some(2.0));
        assert_eq!(s.next_after(0.5), Some(1.0));
        assert_eq!(s.next_after(3.0), None);
        assert!(s.any_in(0.5, 1.0) && s.any_in(1.5, 2.5) && !s.any_in(1.0, 1.9));
        assert!(!s.any_in(3.0, 10.0));
    }
}
