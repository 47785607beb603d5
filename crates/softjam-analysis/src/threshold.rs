//! Threshold fields χ_q: exactly floor(f·N + 0.5) particles get 1, those with the largest q;
//! ties go to the lower index; NaN ranks last.

use std::cmp::Ordering;

/// How many particles are hot for a fraction f of N.
pub fn hot_count(n: usize, fraction: f64) -> usize {
    ((fraction * n as f64 + 0.5).floor() as usize).min(n)
}

/// χ as 0/1 per particle.
pub fn threshold(q: &[f64], fraction: f64) -> Vec<u8> {
    let k = hot_count(q.len(), fraction);
    let mut order: Vec<usize> = (0..q.len()).collect();
    // Largest first; NaN after every number; equal values by increasing index.
    order.sort_by(|&a, &b| {
        let by_value = match (q[a].is_nan(), q[b].is_nan()) {
            (true, true) => Ordering::Equal,
            (true, false) => Ordering::Greater,
            (false, true) => Ordering::Less,
            (false, false) => q[b].total_cmp(&q[a]),
        };
        by_value.then(a.cmp(&b))
    });
    let mut chi = vec![0u8; q.len()];
    for &i in &order[..k] {
        chi[i] = 1;
    }
    chi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_count_ties_to_lower_index_nan_last() {
        assert_eq!(hot_count(1000, 0.1), 100);
        assert_eq!(hot_count(15, 0.1), 2); // floor(1.5 + 0.5)
        assert_eq!(hot_count(14, 0.1), 1); // floor(1.4 + 0.5)
        let q = [1.0, 5.0, 5.0, f64::NAN, 5.0, 0.0, 2.0, 3.0, 4.0, 1.0];
        // 10 particles, 1 hot: the first of the three 5.0 values.
        assert_eq!(threshold(&q, 0.1), vec![0, 1, 0, 0, 0, 0, 0, 0, 0, 0]);
        // 3 hot: all three 5.0 values.
        let c = threshold(&q, 0.3);
        assert_eq!(c, vec![0, 1, 1, 0, 1, 0, 0, 0, 0, 0]);
        let all_nan = [f64::NAN; 20];
        assert_eq!(
            threshold(&all_nan, 0.1),
            [vec![1u8, 1], vec![0; 18]].concat()
        );
        let mixed = [f64::NAN, 0.0, f64::NAN, -1.0];
        assert_eq!(threshold(&mixed, 0.5), vec![0, 1, 0, 1]);
    }
}
