use crate::Vector;

/// One particle snapshot in particle-identity order: what leaves the simulator and what the
/// analyses read. Positions are wrapped into [0, L) with integer image counts beside them.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame<const D: usize> {
    pub step: u64,
    pub t: f64,
    pub box_side: f64,
    pub radii: Vec<f64>,
    pub positions: Vec<Vector<D>>,
    pub images: Vec<[i32; D]>,
    /// v_i = F_i on the configuration at t.
    pub velocities: Vec<Vector<D>>,
}

impl<const D: usize> Frame<D> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Unwrapped position of particle i.
    pub fn unwrapped(&self, i: usize) -> Vector<D> {
        let mut y = self.positions[i];
        for k in 0..D {
            y[k] += f64::from(self.images[i][k]) * self.box_side;
        }
        y
    }
}
