//! The stress query [`System::stress`] (types and equations in [`crate::stress`]).

use std::sync::PoisonError;

use glam::{DMat3, DVec3};

use super::{System, VolumeSource};
use crate::field::periodic::MagneticBoundary;
use crate::force::{for_each_pair_force, ForceContext};
use crate::integrate::rigid::{LOWER_PLANE, UPPER_PLANE};
use crate::stress::{PartialStress, StressReport};

/// $\mathbf a\otimes\mathbf b$ with $a$ the row (force) and $b$ the column (lever) index.
#[inline]
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

impl System {
    /// The volume-averaged stress tensor of the current state, by part (kinetic, contact,
    /// magnetic, drag, solvent; equations, sign convention and limits in [`crate::stress`]):
    /// $\sigma_{xz} > 0$ when the fluid resists an upper wall moving in $+x$.
    ///
    /// A query: it re-evaluates the contact forces of the current positions and velocities
    /// (a tangential law with its stored springs, not stretched again) and, with a dipole
    /// slot, the magnetic forces of the current moments through the field operator (one
    /// field evaluation, the same sums as a step) and, under a laterally periodic magnetic
    /// boundary, the lattice-sum virial of the in-plane columns
    /// ([`FieldOperator::lattice_virial`](crate::FieldOperator::lattice_virial): about two
    /// more evaluations, uncached), $O(N + \text{contacts})$ besides that. It
    /// changes nothing. Call it after [`step`](Self::step) or
    /// [`update_forces`](Self::update_forces); with a contact damping the re-evaluated
    /// forces use the current velocities, which under velocity Verlet are half a step later
    /// than those of the step's force evaluation.
    ///
    /// With rigid contacts ([`crate::Overdamped::rigid`]) the contact part is the virial of
    /// the last projection's constraint forces; with rigid planes
    /// ([`RigidContacts::with_box_walls`](crate::integrate::RigidContacts::with_box_walls))
    /// it includes each sphere's plane constraint, levered from its contact point on the
    /// plane ($\sigma^\mathrm c_{zz} = -P R/V$ for a sphere pressed onto a plane by $P$),
    /// and `max_relative_overlap` includes the sphere-plane overlaps (relative to the
    /// sphere's radius).
    ///
    /// ```
    /// use mrfluid::prelude::*;
    /// // two spheres pressed 10 nm into each other along x, open box of 1e-15 m^3
    /// let r = 0.5e-6;
    /// let pos = [DVec3::ZERO, DVec3::new(2.0 * r - 10e-9, 0.0, 0.0)];
    /// let mut sys = System::builder()
    ///     .non_magnetic_particles(&pos, r)
    ///     .contacts(Hertz::new(1e9, 0.3)?)
    ///     .fluid_volume(1e-15)
    ///     .allow_overlap(0.05)
    ///     .build()?;
    /// sys.update_forces()?;
    /// let s = sys.stress();
    /// // repulsion along x: a compressive (negative) sigma_xx, nothing in z
    /// let f = sys.forces()[1].x; // force on the right sphere, pushing it out (+x)
    /// let sxx = s.contact.x_axis.x;
    /// assert!((sxx + f * (2.0 * r - 10e-9) / 1e-15).abs() < 1e-12 * sxx.abs());
    /// assert!(sxx < 0.0 && s.contact.z_axis == DVec3::ZERO);
    /// assert_eq!(s.magnetic_boundary, MagneticBoundary::Open);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn stress(&self) -> StressReport {
        let (st, m) = (&self.state, &self.models);
        let sim_box = &m.sim_box;
        let nm = m.n_mobile;
        let (volume, volume_source) = match sim_box.volume() {
            Some(v) => (v, VolumeSource::Box),
            None => (m.fluid_volume, m.volume_source),
        };
        // 1/V, zero for an unbounded sample
        let inv_v = if volume.is_finite() && volume > 0.0 {
            1.0 / volume
        } else {
            0.0
        };
        let lever_origin = if sim_box.has_walls() {
            0.5 * (sim_box.lo() + sim_box.hi())
        } else if nm > 0 {
            st.positions[..nm].iter().copied().sum::<DVec3>() / nm as f64
        } else {
            DVec3::ZERO
        };
        let periodic = sim_box.is_periodic_xy();
        let overdamped = m.integrator.is_overdamped();

        // kinetic: peculiar velocities relative to the drag's flow
        let mut kinetic = DMat3::ZERO;
        if !overdamped {
            for i in 0..nm {
                let u = match &m.drag {
                    Some(d) => d.fluid_velocity(st.positions[i], st.time),
                    None => DVec3::ZERO,
                };
                let dv = st.velocities[i] - u;
                kinetic += outer(dv, dv) / m.inv_mass[i];
            }
        }

        // contacts: pair virial over the pairs the law sees
        let mut contact = DMat3::ZERO;
        let mut max_relative_overlap = 0.0f64;
        if m.integrator.rigid_contacts().is_some() {
            // rigid contacts: the constraint forces of the last projection, per pair
            for &(i, j, f) in &self.scratch.constraint_pairs {
                let i = i as usize;
                // the lever from the partner: the other centre, or the contact point on a
                // rigid plane, (x_i, y_i, z_lo) or (x_i, y_i, z_hi)
                let (d, overlap, r_min) = match j {
                    LOWER_PLANE | UPPER_PLANE => {
                        let z_plane = if j == LOWER_PLANE {
                            sim_box.z_lo()
                        } else {
                            sim_box.z_hi()
                        };
                        let dz = st.positions[i].z - z_plane;
                        (DVec3::new(0.0, 0.0, dz), m.radii[i] - dz.abs(), m.radii[i])
                    }
                    _ => {
                        let j = j as usize;
                        let d = sim_box.minimum_image(st.positions[i] - st.positions[j]);
                        (
                            d,
                            m.radii[i] + m.radii[j] - d.length(),
                            m.radii[i].min(m.radii[j]),
                        )
                    }
                };
                if overlap > 0.0 {
                    max_relative_overlap = max_relative_overlap.max(overlap / r_min);
                }
                contact += outer(f, d);
            }
        } else if let Some(law) = &m.contacts {
            let mut ctx = ForceContext::new(&st.positions, &st.velocities, &m.radii)
                .with_angular_velocities(&st.angular_velocities)
                .with_inverse_masses(&m.inv_mass_all)
                .with_box(sim_box)
                .with_mobile(nm)
                .with_time(st.time);
            if let Some(list) = &self.scratch.neighbours {
                ctx = ctx.with_neighbours(list);
            }
            for_each_pair_force(&**law, &ctx, Some(&st.contacts), |pair, f| {
                if pair.overlap > 0.0 {
                    max_relative_overlap =
                        max_relative_overlap.max(pair.overlap / pair.r_i.min(pair.r_j));
                }
                contact += outer(f.force, pair.distance * pair.normal);
            });
        }

        // magnetic: per-particle forces of the current moments, one-body levers (the
        // lever-z column); the in-plane block of a periodic boundary from the lattice virial
        let nmag = m.n_magnetic;
        let mut mag_sum = DMat3::ZERO;
        let mut lattice = None;
        let mut torque = DVec3::ZERO;
        if m.dipoles.is_some() && nmag > 0 {
            let mut fields = vec![DVec3::ZERO; nmag];
            let mut forces = vec![DVec3::ZERO; nmag];
            let mut op = m.field_op.lock().unwrap_or_else(PoisonError::into_inner);
            let (pos, mom) = (&st.positions[..nmag], &st.moments[..]);
            op.fields_and_forces(pos, mom, &mut fields, &mut forces);
            for (p, f) in pos.iter().zip(&forces) {
                mag_sum += outer(*f, *p - lever_origin);
            }
            if m.magnetic_boundary != MagneticBoundary::Open {
                lattice = op.lattice_virial(pos, mom);
                // sum_i m_i x B_i: the rotation identity's correction
                torque = mom.iter().zip(&fields).map(|(mi, b)| mi.cross(*b)).sum();
            }
        }
        let z_col = -inv_v * mag_sum.z_axis;
        let magnetic = match (m.magnetic_boundary, lattice) {
            (MagneticBoundary::Open, _) => PartialStress::full(-inv_v * mag_sum),
            _ if m.dipoles.is_none() || nmag == 0 => PartialStress::full(DMat3::ZERO),
            (MagneticBoundary::Slab, Some(d)) => {
                // sigma_zb = sigma_bz + (1/V) sum_i (m_b B_z - m_z B_b): with
                // (m x B)_y = m_z B_x - m_x B_z and (m x B)_x = m_y B_z - m_z B_y
                let zx = z_col.x - inv_v * torque.y;
                let zy = z_col.y + inv_v * torque.x;
                let d = inv_v * d;
                PartialStress::full(DMat3::from_cols(
                    DVec3::new(d.x_axis.x, d.x_axis.y, zx),
                    DVec3::new(d.y_axis.x, d.y_axis.y, zy),
                    z_col,
                ))
            }
            (_, Some(d)) => PartialStress::column_and_in_plane(z_col, inv_v * d),
            (_, None) => PartialStress::column_only(z_col),
        };

        // drag: one-body forces
        let mut drag_sum = DMat3::ZERO;
        if let Some(d) = &m.drag {
            for i in 0..nm {
                let f = if overdamped {
                    -st.forces[i]
                } else {
                    m.drag_coefficient[i]
                        * (d.fluid_velocity(st.positions[i], st.time) - st.velocities[i])
                };
                drag_sum += outer(f, st.positions[i] - lever_origin);
            }
        }
        let drag = if periodic && m.drag.is_some() {
            // one-body forces transmit nothing across a plane x = c or y = c of a laterally
            // periodic sample: zero in-plane columns (crate::stress)
            let z = -inv_v * drag_sum.z_axis;
            PartialStress::full(DMat3::from_cols(DVec3::ZERO, DVec3::ZERO, z))
        } else {
            PartialStress::full(-inv_v * drag_sum)
        };

        // solvent: Newtonian Couette stress between the walls
        let viscosity = m.drag.as_ref().and_then(|d| d.newtonian_viscosity());
        let shear_rate = self.wall_shear_rate();
        let solvent = match viscosity {
            Some(eta) => {
                let g = eta * shear_rate;
                DMat3::from_cols(DVec3::new(0.0, 0.0, g.x), DVec3::new(0.0, 0.0, g.y), g)
            }
            None => DMat3::ZERO,
        };

        StressReport {
            kinetic: -inv_v * kinetic,
            contact: -inv_v * contact,
            magnetic,
            drag,
            solvent,
            volume,
            volume_source,
            magnetic_boundary: m.magnetic_boundary,
            lever_origin,
            viscosity,
            shear_rate,
            max_relative_overlap,
            omitted_force_fields: m.user_forces.len(),
        }
    }

    /// The walls' shear rate [1/s], $\dot{\boldsymbol\gamma} = (\mathbf v_\mathrm{upper} -
    /// \mathbf v_\mathrm{lower})/h$ with $h$ the gap and its $z$ component set to 0 (zero
    /// without walls).
    pub(super) fn wall_shear_rate(&self) -> DVec3 {
        let m = &self.models;
        if m.lower_wall.is_empty() || m.upper_wall.is_empty() || !m.sim_box.has_walls() {
            return DVec3::ZERO;
        }
        let nm = m.n_mobile;
        let v_lo = m.prescribed[m.lower_wall.start - nm];
        let v_hi = m.prescribed[m.upper_wall.start - nm];
        let g = (v_hi - v_lo) / m.sim_box.gap();
        DVec3::new(g.x, g.y, 0.0)
    }
}
