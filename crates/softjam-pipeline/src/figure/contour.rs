//! Contour lines of a function sampled on a grid (marching squares), for the joint histogram.

pub type Segment = ((f64, f64), (f64, f64));

/// Segments of the level set {f = level} of f sampled at (x[i], y[j]) as f[j][i]; cells with a
/// NaN corner are left out. Saddle cells are split by the value at the cell's centre.
pub fn segments(x: &[f64], y: &[f64], f: &[Vec<f64>], level: f64) -> Vec<Segment> {
    let mut out = Vec::new();
    for j in 0..y.len().saturating_sub(1) {
        for i in 0..x.len().saturating_sub(1) {
            // Corners counter-clockwise from (i, j).
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v = c.map(|(a, b)| f[b][a]);
            if v.iter().any(|z| z.is_nan()) {
                continue;
            }
            let p = c.map(|(a, b)| (x[a], y[b]));
            // Where the level crosses the edge from corner e to corner e + 1.
            let cross = |e: usize| {
                let (a, b) = (e, (e + 1) % 4);
                let w = (level - v[a]) / (v[b] - v[a]);
                (
                    p[a].0 + w * (p[b].0 - p[a].0),
                    p[a].1 + w * (p[b].1 - p[a].1),
                )
            };
            let above = v.map(|z| z >= level);
            let edges: Vec<usize> = (0..4).filter(|&e| above[e] != above[(e + 1) % 4]).collect();
            match edges.len() {
                2 => out.push((cross(edges[0]), cross(edges[1]))),
                4 => {
                    // A saddle: pair the edges so the centre's side stays connected.
                    let centre_above = v.iter().sum::<f64>() / 4.0 >= level;
                    if centre_above == above[0] {
                        out.push((cross(0), cross(3)));
                        out.push((cross(1), cross(2)));
                    } else {
                        out.push((cross(0), cross(1)));
                        out.push((cross(2), cross(3)));
                    }
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contours_of_a_paraboloid_are_circles() {
        let g: Vec<f64> = (0..81).map(|k| -2.0 + f64::from(k) * 0.05).collect();
        let f: Vec<Vec<f64>> = g
            .iter()
            .map(|&y| g.iter().map(|&x| x * x + y * y).collect())
            .collect();
        for r in [0.5f64, 1.0, 1.7] {
            let s = segments(&g, &g, &f, r * r);
            // The polygon's perimeter approaches 2πr.
            let len: f64 = s
                .iter()
                .map(|((a, b), (c, d))| ((a - c).powi(2) + (b - d).powi(2)).sqrt())
                .sum();
            assert!(
                (len / (2.0 * std::f64::consts::PI * r) - 1.0).abs() < 0.01,
                "r = {r}: {len}"
            );
            for ((a, b), (c, d)) in s {
                for (x, y) in [(a, b), (c, d)] {
                    assert!(((x * x + y * y).sqrt() - r).abs() < 0.01);
                }
            }
        }
        assert!(
            segments(&g, &g, &f, 100.0).is_empty(),
            "a level above the grid has none"
        );
    }
}
