use glam::DVec3;

use super::ForceContext;
use crate::dipole::dipole_energy;

/// Magnetic dipole-dipole forces between the magnetic particles (paper Eqs. 3-4), with the
/// self-consistent moments of the current configuration, summed by the system's
/// [`FieldOperator`](crate::FieldOperator).
///
/// A scene takes it in its dipole slot (`SystemBuilder::dipoles`); the sums honour the
/// system's magnetic boundary (periodic and pole images through the field operator).
/// Non-magnetic particles never enter. The time-step estimate uses the force between two
/// touching particles at the applied field.
#[derive(Debug, Clone, Default)]
pub struct DipoleForce {
    fields: Vec<DVec3>,
    forces: Vec<DVec3>,
}

impl DipoleForce {
    /// The dipole force field.
    pub fn new() -> Self {
        Self::default()
    }
}

impl DipoleForce {
    /// Adds the dipole forces \[N\] on the magnetic particles of `ctx` to `forces`.
    pub(crate) fn add_forces(&mut self, ctx: &mut ForceContext<'_>, forces: &mut [DVec3]) {
        let n = ctx.n_magnetic();
        // One particle still feels its periodic or mirror images.
        if n == 0 {
            return;
        }
        let positions = &ctx.positions()[..n];
        let moments = ctx.moments();
        self.fields.resize(n, DVec3::ZERO);
        self.forces.resize(n, DVec3::ZERO);
        if let Some(op) = ctx.field_operator() {
            op.fields_and_forces(positions, moments, &mut self.fields, &mut self.forces);
            for (f, df) in forces[..n].iter_mut().zip(&self.forces) {
                *f += *df;
            }
        }
    }

    /// Total dipolar energy $\sum_{i<j} E_{ij}$ (Eq. 2) at the current moments \[J\], as
    /// $-\frac12\sum_i\mathbf m_i\cdot\mathbf B_i$ with the fields of the system's field
    /// operator, so that it honours the magnetic boundary (periodic images and pole images
    /// included; for the Ewald sums the self-energy of the screening is removed).
    pub(crate) fn energy(&self, ctx: &mut ForceContext<'_>) -> Option<f64> {
        let n = ctx.n_magnetic();
        let p = ctx.positions()[..n].to_vec();
        let m = ctx.moments().to_vec();
        if let Some(op) = ctx.field_operator() {
            let mut fields = vec![DVec3::ZERO; n];
            op.fields(&p, &m, &mut fields);
            return Some(-0.5 * m.iter().zip(&fields).map(|(m, b)| m.dot(*b)).sum::<f64>());
        }
        let mut e = 0.0;
        for i in 0..n {
            for j in (i + 1)..n {
                e += dipole_energy(p[i] - p[j], m[i], m[j]);
            }
        }
        Some(e)
    }
}
