//! Changing a built [`System`] between steps: wall velocities, the drag law (and with it
//! the fluid flow), and the particle positions. Every setter validates its input as
//! [`SystemBuilder::build`](super::SystemBuilder::build) does and leaves the system as it was
//! when it returns an error. What does not depend on the change stays: the moments are kept
//! as the warm start of the next solve, the field operator keeps what is still valid for
//! the positions (it detects a change of positions itself), and the time-step check uses
//! the new models from the next step on.

use glam::DVec3;

use super::builder::{check_in_box, find_overlap, BuildError, TOUCH_TOLERANCE};
use super::System;
use crate::error::ParameterError;
use crate::force::{ContactState, Drag};

impl System {
    /// Sets the velocities \[m/s\] of the lower and the upper wall
    /// ([`SystemBuilder::walls`](super::SystemBuilder::walls)) from the next step on; e.g. an
    /// upper wall moving along x shears the fluid as in a clutch. Positions, moments and the
    /// solver's warm start are untouched, so the next step costs what a step at unchanged
    /// walls costs. The drag's fluid flow is the drag law's (a Couette profile of
    /// [`Stokes`](crate::Stokes) does not follow the walls by itself: set it with
    /// [`set_drag`](Self::set_drag)).
    ///
    /// # Errors
    /// [`BuildError::Parameter`] for a non-finite velocity; [`BuildError::Inconsistent`] if
    /// the scene has no walls.
    pub fn set_wall_velocities(&mut self, lower: DVec3, upper: DVec3) -> Result<(), BuildError> {
        for v in [lower, upper] {
            if !v.is_finite() {
                return Err(ParameterError::NotFinite {
                    name: "wall velocity [m/s]",
                    value: v.x + v.y + v.z,
                }
                .into());
            }
        }
        if self.models.lower_wall.is_empty() && self.models.upper_wall.is_empty() {
            return Err(BuildError::Inconsistent {
                reason: "the scene has no walls to move: add .walls(spacing, radius) at build",
            });
        }
        let n_mobile = self.models.n_mobile;
        for (range, v) in [
            (self.models.lower_wall.clone(), lower),
            (self.models.upper_wall.clone(), upper),
        ] {
            for i in range {
                self.models.prescribed[i - n_mobile] = v;
                self.state.velocities[i] = v;
            }
        }
        Ok(())
    }

    /// Replaces the drag law (for example a [`Stokes`](crate::Stokes) drag with another
    /// viscosity or another fluid flow, [`FluidVelocity`](crate::force::FluidVelocity))
    /// from the next step on. The drag coefficients of the overdamped mobility and the
    /// time-step check follow the new law; moments and positions are untouched.
    ///
    /// # Errors
    /// [`BuildError::Parameter`] if the law gives a non-positive or non-finite drag
    /// coefficient for a particle of the scene; the old law then stays.
    pub fn set_drag(&mut self, drag: impl Drag + 'static) -> Result<(), BuildError> {
        let gamma: Vec<f64> = self.models.radii[..self.models.n_mobile]
            .iter()
            .map(|r| drag.drag_coefficient(*r))
            .collect();
        if let Some(&g) = gamma.iter().find(|g| !(**g > 0.0 && g.is_finite())) {
            return Err(ParameterError::NotPositive {
                name: "drag coefficient [kg/s] of the drag law",
                value: g,
            }
            .into());
        }
        let gamma_r = rotational_drag(&drag, &self.models.radii[..self.models.n_mobile])?;
        self.models.drag = Some(Box::new(drag));
        self.models.drag_coefficient = gamma;
        self.models.rotational_drag_coefficient = gamma_r;
        self.state.forces_current = false;
        self.refresh_time_step();
        Ok(())
    }

    /// Moves the mobile particles (indices `0..n_mobile()`, magnetic first) to `positions`
    /// \[m\], e.g. positions read back from a saved frame, or a displaced configuration for
    /// a finite difference. Checked as at build: finite, inside the walls, no magnetic
    /// overlap beyond [`SystemBuilder::allow_overlap`](super::SystemBuilder::allow_overlap)
    /// and no overlap with wall spheres (distances by minimum image). The moments are kept
    /// as the warm start of the next solve (they are no longer self-consistent:
    /// [`is_solved`](Self::is_solved) turns false); velocities are kept; the moment
    /// predictor's history and the tangential contact histories start afresh (they belong
    /// to the old trajectory); the contact list is rebuilt.
    ///
    /// # Errors
    /// [`BuildError::Inconsistent`] if the length is not `n_mobile()`;
    /// [`BuildError::NonFinitePosition`], [`BuildError::OutsideBox`], [`BuildError::Overlap`],
    /// [`BuildError::WallOverlap`] as at build. On error nothing changes.
    pub fn set_positions(&mut self, positions: &[DVec3]) -> Result<(), BuildError> {
        let m = &self.models;
        if positions.len() != m.n_mobile {
            return Err(BuildError::Inconsistent {
                reason: "set_positions needs exactly one position per mobile particle \
                         (magnetic and non-magnetic, not the walls)",
            });
        }
        if let Some((index, p)) = positions.iter().enumerate().find(|(_, p)| !p.is_finite()) {
            return Err(BuildError::NonFinitePosition {
                index,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        check_in_box(positions, &m.sim_box)?;
        let mut all = self.state.positions.clone();
        all[..m.n_mobile].copy_from_slice(positions);
        let allowed = m.allow_overlap.max(TOUCH_TOLERANCE);
        if let Some((i, j, distance)) = find_overlap(
            &all,
            &m.radii,
            m.n_magnetic,
            m.n_mobile,
            allowed,
            &m.sim_box,
        ) {
            return Err(BuildError::overlap(
                &all,
                &m.radii,
                (i, j, distance),
                m.n_mobile,
                &m.lower_wall,
                &m.sim_box,
                m.allow_overlap,
            ));
        }
        self.state.positions = all;
        self.state.solved = false;
        self.state.forces_current = false;
        self.state.contacts = ContactState::new();
        self.scratch.history = 0;
        if let Some(list) = self.scratch.neighbours.as_mut() {
            list.rebuild(
                &self.state.positions,
                &self.models.radii,
                self.models.n_mobile,
                &self.models.sim_box,
            );
        }
        Ok(())
    }
}

/// The rotational drag coefficients [N m s] of `drag` for `radii` \[m\] (empty when the drag
/// has no rotational resistance).
///
/// # Errors
/// [`BuildError::Parameter`] for a non-positive or non-finite coefficient.
pub(super) fn rotational_drag(
    drag: &(impl Drag + ?Sized),
    radii: &[f64],
) -> Result<Vec<f64>, BuildError> {
    let mut out = Vec::with_capacity(radii.len());
    for &r in radii {
        match drag.rotational_drag_coefficient(r) {
            Some(g) if g > 0.0 && g.is_finite() => out.push(g),
            Some(g) => {
                return Err(ParameterError::NotPositive {
                    name: "rotational drag coefficient [N m s] of the drag law",
                    value: g,
                }
                .into())
            }
            None => return Ok(Vec::new()),
        }
    }
    Ok(out)
}
