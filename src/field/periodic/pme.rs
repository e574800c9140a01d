//! Placeholder for the particle-mesh reciprocal sum (replaced by the SPME implementation):
//! delegates to the plain wave-vector sum so that the API can be exercised.

use glam::DVec3;

use super::kspace::KSpace;

/// Reciprocal sum (placeholder: plain wave-vector sum).
#[derive(Debug, Clone)]
pub(crate) struct Pme {
    k: KSpace,
}

impl Pme {
    pub(crate) fn new(
        _lo: DVec3,
        lengths: DVec3,
        alpha: f64,
        _mesh: [usize; 3],
        _order: usize,
    ) -> Self {
        Self {
            k: KSpace::new(lengths, alpha, 1e-12),
        }
    }
    pub(crate) fn parameters_for(
        _lengths: DVec3,
        _alpha: f64,
        _target: f64,
    ) -> ([usize; 3], usize) {
        ([0; 3], 0)
    }
    pub(crate) fn set_threads(&mut self, _threads: usize) {}
    pub(crate) fn apply(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        h: &mut [DVec3],
        g: Option<&mut [DVec3]>,
    ) {
        self.k.load(positions, moments);
        match g {
            Some(g) => {
                for i in 0..positions.len() {
                    let (a, b) = self.k.at(positions[i], moments[i], true);
                    h[i] = a;
                    g[i] = b;
                }
            }
            None => {
                for i in 0..positions.len() {
                    h[i] = self.k.at(positions[i], moments[i], false).0;
                }
            }
        }
    }
    pub(crate) fn field_at_points(
        &mut self,
        positions: &[DVec3],
        moments: &[DVec3],
        points: &[DVec3],
        out: &mut [DVec3],
    ) {
        self.k.load(positions, moments);
        for (p, o) in points.iter().zip(out.iter_mut()) {
            *o = self.k.at(*p, DVec3::ZERO, false).0;
        }
    }
    pub(crate) fn memory_bytes(&self) -> usize {
        self.k.len() * 64
    }
}
