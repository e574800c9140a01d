//! The volume-averaged stress tensor of a sample ([`System::stress`](crate::System::stress)):
//! kinetic, contact, magnetic, drag and solvent parts, and what each means at the walls.
//!
//! # Sign convention and index order
//! Rheology's: $\sigma_{\alpha\beta}$ is the $\alpha$ component of the force per area that
//! the material on the $+\beta$ side of a plane exerts on the material on the $-\beta$ side.
//! A fluid sheared by an upper wall moving in $+x$ resists it, the wall drags the fluid
//! forward, and the shear stress $\tau = \sigma_{xz}$ is **positive**; a compressed sample has
//! negative normal stresses (the pressure is $p = -\tfrac13\operatorname{tr}\sigma$). The
//! first index is the force component, the second the lever (branch vector) component: in
//! [`glam::DMat3`]'s column-major storage, column $\beta$ (`x_axis`, `y_axis`, `z_axis`)
//! holds the lever component $\beta$, so `z_axis` is $(\sigma_{xz}, \sigma_{yz}, \sigma_{zz})$.
//! With friction or drag torques the tensor need not be symmetric.
//!
//! # The parts (virial form)
//! With $V$ the volume of the sample ([`StressReport::volume`]), mobile particles $i$ of mass
//! $m_i$, velocity $\mathbf v_i$ and the solvent's velocity $\mathbf u(\mathbf r)$ of the drag
//! law, contact pairs $(i, j)$ with the minimum-image pair vector
//! $\mathbf r_{ij} = \mathbf r_i - \mathbf r_j$ and the contact force $\mathbf F_{ij}$ on $i$
//! (normal and tangential, e.g. of `HertzMindlin`), and one-body forces $\mathbf F_i$ with the
//! lever $\mathbf r_i - \mathbf r_0$ from the origin $\mathbf r_0$
//! ([`StressReport::lever_origin`]):
//!
//! $$ \sigma^\mathrm{kin}\_{\alpha\beta} = -\frac1V\sum_i m_i\\,(v_{i,\alpha} - u_\alpha(\mathbf r_i))
//!    \\,(v_{i,\beta} - u_\beta(\mathbf r_i)), $$
//!
//! $$ \sigma^\mathrm{c}\_{\alpha\beta} = -\frac1V\sum_{(i,j)} F_{ij,\alpha}\\,r_{ij,\beta},\qquad
//!    \sigma^\mathrm{mag}\_{\alpha\beta} = -\frac1V\sum_i F^\mathrm{mag}\_{i,\alpha}\\,(r_i - r_0)\_\beta,
//!    \qquad
//!    \sigma^\mathrm{drag}\_{\alpha\beta} = -\frac1V\sum_i F^\mathrm{drag}\_{i,\alpha}\\,(r_i - r_0)\_\beta, $$
//!
//! $$ \sigma^\mathrm{solv}\_{\alpha\beta} = \eta\\,(\dot\gamma_\alpha\delta_{\beta z} +
//!    \dot\gamma_\beta\delta_{\alpha z}),\qquad
//!    \dot{\boldsymbol\gamma} = \frac{\mathbf v_\mathrm{upper} - \mathbf v_\mathrm{lower}}{z_\mathrm{hi} - z_\mathrm{lo}}
//!    \\;(\dot\gamma_z = 0), $$
//!
//! the last the Newtonian stress of the solvent in plane Couette flow between the walls,
//! with the viscosity of the drag law ([`Drag::newtonian_viscosity`](crate::Drag::newtonian_viscosity);
//! a drag without one gives no solvent part, and [`StressReport::viscosity`] is `None`).
//! Contact pairs include those of a mobile particle with a wall sphere (lever $\mathbf r_{ij}$
//! to the wall sphere's centre); pairs of two wall spheres are left out. With rigid
//! contacts ([`Overdamped::rigid`](crate::Overdamped::rigid)) $\mathbf F_{ij}$ is the pair's
//! constraint force in the last step's projection (its accumulated impulse over the time
//! step, [`System::constraint_forces`](crate::System::constraint_forces) per particle), not
//! the contact law's force. Under the
//! [`Overdamped`](crate::Overdamped) integrator the particles have no inertia: the kinetic
//! part is zero and the drag on particle $i$ is minus the other forces of the last
//! evaluation, $\mathbf F^\mathrm{drag}\_i = -\mathbf F_i$ (what the integrator used); under
//! velocity Verlet it is $\gamma_i(\mathbf u(\mathbf r_i) - \mathbf v_i)$ at the current
//! state. User force fields are not in any part ([`StressReport::omitted_force_fields`]).
//!
//! # What is exact under which boundary
//! **The lever-$z$ column** ($\beta = z$: $\sigma_{xz}$, $\sigma_{yz}$, $\sigma_{zz}$) is exact for
//! every magnetic boundary. The box is not periodic in $z$, so a lateral image
//! $\mathbf r_j + (n_1L_x, n_2L_y, 0)$ has the same $z_j$, and for any pair forces, images
//! included, $\mathbf F_{ij}^{(\mathbf n)} = -\mathbf F_{ji}^{(-\mathbf n)}$ gives
//!
//! $$ \sum_i z_i\\,\mathbf F_i = \sum_i\sum_{j,\mathbf n} z_i\\,\mathbf F_{ij}^{(\mathbf n)}
//!    = \frac12\sum_{i,j,\mathbf n}(z_i - z_j)\\,\mathbf F_{ij}^{(\mathbf n)}, $$
//!
//! the lattice-sum pair virial's $z$ column, from the per-particle magnetic forces alone.
//! Between ideal poles the images in the iron are not particles: their forces on the
//! particles are the poles' traction. An ideal pole is an infinite uniform plane, so it is
//! invariant under its own lateral translation and feels no lateral force: the lateral
//! pole forces on the particles sum to zero and the shear rows $\sigma_{xz}$, $\sigma_{yz}$
//! have no pole term; the normal traction of the poles (their magnetic attraction) enters
//! $\sigma_{zz}$ through the lever from $\mathbf r_0$. The momentum balance of the mobile
//! particles makes this column the boundaries' traction: with the walls' sphere centres on
//! the planes $z_\mathrm{lo}$, $z_\mathrm{hi}$, the volume $V = L_xL_y(z_\mathrm{hi} - z_\mathrm{lo})$ and
//! the lever origin on the mid-plane, $\sum_i(z_i - z_0)\\,F_{i,\alpha} =
//! \tfrac{\mathrm d}{\mathrm dt}\sum_i m_i(z_i - z_0)v_{i,\alpha} - \sum_i m_iv_{i,z}v_{i,\alpha}$
//! averages in a steady state to
//!
//! $$ \langle\sigma_{\alpha z}\rangle = \tfrac12\langle s^\mathrm{lower}\_\alpha + s^\mathrm{upper}\_\alpha\rangle, $$
//!
//! the mean of the stress read at the two boundaries,
//! $\mathbf s^\mathrm{upper} = -\mathbf F_\mathrm{upper}/A$ (the traction the upper wall exerts on the sample) and
//! $\mathbf s^\mathrm{lower} = \mathbf F_\mathrm{lower}/A$ (minus the lower wall's traction:
//! its outward normal is $-z$), with $\mathbf F$ the forces the particles exert on the
//! walls, plus the solvent's on both sides (`WallReport::fluid_stress`). For the shear rows ($\alpha = x, y$) that is
//! all, poles or not; for $\sigma_{zz}$ between ideal poles it also holds the poles' mean
//! normal (magnetic) traction, which the wall report does not see. The identity is written
//! with full velocities; the kinetic part uses velocities relative to the flow, which
//! differs by the rate of change of $\sum_i m_i\dot\gamma_\alpha(z_i - z_\mathrm{lo})^2/2$
//! (Couette flow: $u_\alpha = \dot\gamma_\alpha(z - z_\mathrm{lo})$ plus the lower wall's
//! velocity), zero on average in a steady state. The mid-plane origin matters for one-body
//! forces whose sum is not zero (the drag in shear, the poles' normal pull): it weighs both
//! walls equally. In a static equilibrium the identity holds at every instant.
//!
//! **The in-plane columns** ($\beta = x, y$) of the contact part are exact everywhere
//! (short-range pair forces with minimum-image pair vectors). Those of the magnetic part are
//! exact for the open boundary (all forces are pair forces between the particles, whose sum
//! vanishes, so the origin drops out). Under the slab and pole boundaries
//! $\sum_i x_i\\,\mathbf F_i$ of wrapped positions is not the virial; there the in-plane
//! block comes from the **lattice-sum virial**, the strain derivative of the dipole energy
//! per cell at fixed moments,
//!
//! $$ \sigma^\mathrm{mag}\_{\alpha\beta} = \frac1V\frac{\partial U}{\partial\varepsilon_{\alpha\beta}},
//!    \qquad \alpha, \beta \in \\{x, y\\}, $$
//!
//! with the lattice and every position strained in the plane
//! ([`FieldOperator::lattice_virial`](crate::FieldOperator::lattice_virial); its real- and
//! reciprocal-space parts in [`PeriodicSum::strain_derivative`](crate::field::periodic::PeriodicSum::strain_derivative)).
//! At fixed moments this is the derivative the forces are (the moments of a converged
//! solve make the energy stationary in them, so their change under the strain does not
//! enter to first order). The same formula gives the lever-$z$ column for an open sample,
//! and the two agree for a compact cluster in a wide slab (`tests/lattice_virial.rs`).
//! The remaining entries $\sigma_{zx}$, $\sigma_{zy}$ follow for the slab from rotation
//! invariance (a layer in vacuum does not change when it is turned as a whole, moments
//! and lattice with it):
//!
//! $$ \sigma^\mathrm{mag}\_{z\beta} = \sigma^\mathrm{mag}\_{\beta z} + \frac1V\sum_i
//!    \big(m_{i,\beta}B_{i,z} - m_{i,z}B_{i,\beta}\big), \qquad \beta \in \\{x, y\\}, $$
//!
//! $\mathbf B_i$ the dipolar field at particle $i$ (without the applied field). The sum is
//! the dipolar fields' torque on the moments; for induced moments, parallel to their local
//! field (Eq. 9), it is minus the applied field's torque $\sum_i\mathbf m_i\times\mathbf B_\mathrm a$
//! and vanishes when the sample's moment lies along the applied field. So under the slab
//! the magnetic part has its whole tensor, not symmetric in general. Between ideal poles a tilt of the lattice is not a strain the poles allow
//! (a laterally periodic sample cannot be tilted between two fixed planes), and the poles
//! are not turned with it: there $\sigma_{zx}$, $\sigma_{zy}$ are **not available**
//! ([`PartialStress::tensor`] is `None`, [`PartialStress::in_plane`] gives the in-plane
//! block).
//!
//! **The drag's in-plane columns** are zero in a laterally periodic box. The drag of the
//! model is a one-body force between each particle and the prescribed solvent flow (free
//! draining: the particles do not exchange momentum through the solvent). The stress
//! $\sigma_{\alpha x}$ is the momentum flux through a plane $x = c$ (Irving and Kirkwood;
//! Todd, Evans and Daivis 1995 for the method of planes), whose average over $c$ is the pair
//! virial, and a one-body force carries nothing across such a plane. The sample is
//! homogeneous along $x$ and $y$, so its one-body force density depends on $z$ only and
//! enters the momentum balance $\partial_\beta\sigma_{\alpha\beta} + f_\alpha = 0$ through
//! $\partial_z\sigma_{\alpha z}$ alone: hence its lever-$z$ column above, and a one-body lever
//! $\sum_iF_{i,\alpha}x_i$ of wrapped positions would only measure where the origin lies. In
//! an open box the drag's in-plane columns are given with the lever from $\mathbf r_0$.
//! So the slab has the whole tensor of every part ([`StressReport::total`]); between ideal
//! poles [`StressReport::total_in_plane`] gives the in-plane block of all parts, and with
//! [`StressReport::z_column`] the normal stress differences
//! $N_1 = \sigma_{xx} - \sigma_{zz}$ and $N_2 = \sigma_{zz} - \sigma_{yy}$.

use glam::{DMat2, DMat3, DVec3};

use crate::field::periodic::MagneticBoundary;
use crate::system::VolumeSource;

/// A part of the stress whose lever-$z$ column is always exact but whose other columns may
/// be unavailable (the magnetic part between ideal poles has no $\sigma_{zx}$,
/// $\sigma_{zy}$; see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartialStress {
    z_column: DVec3,
    tensor: Option<DMat3>,
    in_plane: Option<DMat2>,
}

impl PartialStress {
    /// A part with only its lever-$z$ column `z_column` $= (\sigma_{xz}, \sigma_{yz},
    /// \sigma_{zz})$ \[Pa\] known.
    pub(crate) fn column_only(z_column: DVec3) -> Self {
        Self {
            z_column,
            tensor: None,
            in_plane: None,
        }
    }

    /// A part with its lever-$z$ column and its in-plane block $\sigma_{\alpha\beta}$,
    /// $\alpha, \beta\in\\{x, y\\}$ \[Pa\], known, but not $\sigma_{zx}$, $\sigma_{zy}$.
    pub(crate) fn column_and_in_plane(z_column: DVec3, in_plane: DMat2) -> Self {
        Self {
            z_column,
            tensor: None,
            in_plane: Some(in_plane),
        }
    }

    /// A part with the whole tensor \[Pa\] known.
    pub(crate) fn full(tensor: DMat3) -> Self {
        Self {
            z_column: tensor.z_axis,
            tensor: Some(tensor),
            in_plane: Some(DMat2::from_cols(
                tensor.x_axis.truncate(),
                tensor.y_axis.truncate(),
            )),
        }
    }

    /// $(\sigma_{xz}, \sigma_{yz}, \sigma_{zz})$ \[Pa\]: the column with lever $z$, exact for every
    /// boundary.
    pub fn z_column(&self) -> DVec3 {
        self.z_column
    }

    /// $\sigma_{xz}$ \[Pa\], the shear stress of this part.
    pub fn shear(&self) -> f64 {
        self.z_column.x
    }

    /// The whole tensor \[Pa\] where all its columns are defined (magnetic part: open and
    /// slab boundaries; drag: always), `None` otherwise (the magnetic part between ideal
    /// poles, or under a periodic boundary with an operator that has no lattice virial).
    pub fn tensor(&self) -> Option<DMat3> {
        self.tensor
    }

    /// The in-plane block $\begin{pmatrix}\sigma_{xx} & \sigma_{xy}\\\\ \sigma_{yx} &
    /// \sigma_{yy}\end{pmatrix}$ \[Pa\] (column $\beta$ the lever $\beta$, as in
    /// [`glam::DMat2`]) where it is defined: with the whole tensor, and for the magnetic part
    /// between ideal poles, where $\sigma_{zx}$, $\sigma_{zy}$ are not (see the
    /// [module docs](self)). Its diagonal gives the normal stress differences
    /// $N_1 = \sigma_{xx} - \sigma_{zz}$, $N_2 = \sigma_{zz} - \sigma_{yy}$ of this part.
    pub fn in_plane(&self) -> Option<DMat2> {
        self.in_plane
    }
}

/// The stress tensor of the current state ([`System::stress`](crate::System::stress)), by
/// part, in \[Pa\], with the conventions of the [module docs](self) ($\sigma_{xz} > 0$ when the
/// fluid resists an upper wall moving in $+x$).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct StressReport {
    /// Kinetic part $-\frac1V\sum_i m_i\\,\delta\mathbf v_i\otimes\delta\mathbf v_i$ with
    /// $\delta\mathbf v_i = \mathbf v_i - \mathbf u(\mathbf r_i)$ \[Pa\] (zero under the
    /// overdamped integrator).
    pub kinetic: DMat3,
    /// Contact part $-\frac1V\sum_{(i,j)}\mathbf F_{ij}\otimes\mathbf r_{ij}$ \[Pa\], normal and
    /// tangential forces, wall-sphere pairs included (rigid contacts: the constraint forces
    /// of the last projection).
    pub contact: DMat3,
    /// Magnetic part (dipole slot) \[Pa\]: the whole tensor for the open and slab boundaries
    /// (the slab's in-plane columns from the lattice-sum virial), the lever-$z$ column and
    /// the in-plane block between ideal poles.
    pub magnetic: PartialStress,
    /// Drag part \[Pa\]: the whole tensor; in a laterally periodic box its in-plane columns
    /// are zero (a one-body force, see the [module docs](self)).
    pub drag: PartialStress,
    /// The solvent's Newtonian stress $\eta\\,\dot\gamma$ between the walls \[Pa\] (zero
    /// without walls, without a drag or with a drag that has no viscosity).
    pub solvent: DMat3,
    /// The volume $V$ \[m³\] of the averages.
    pub volume: f64,
    /// Where [`volume`](Self::volume) comes from: [`VolumeSource::Box`], the volume between
    /// the walls $L_xL_y(z_\mathrm{hi} - z_\mathrm{lo})$, for a slab (also when a fluid volume
    /// was given: the walls' traction balances the stress over the gap); otherwise the
    /// system's fluid volume ([`VolumeSource::Given`]; [`VolumeSource::Unbounded`] gives
    /// zero stresses).
    pub volume_source: VolumeSource,
    /// The magnetic boundary of the sums behind [`magnetic`](Self::magnetic).
    pub magnetic_boundary: MagneticBoundary,
    /// The origin $\mathbf r_0$ \[m\] of the one-body levers: the box centre in $x$, $y$ and the
    /// mid-plane $\tfrac12(z_\mathrm{lo} + z_\mathrm{hi})$ for a slab, the centroid of the
    /// mobile particles otherwise.
    pub lever_origin: DVec3,
    /// The viscosity $\eta$ \[Pa s\] of the solvent part, `None` when the drag has none.
    pub viscosity: Option<f64>,
    /// The walls' shear rate $\dot{\boldsymbol\gamma} = (\mathbf v_\mathrm{upper} -
    /// \mathbf v_\mathrm{lower})/(z_\mathrm{hi} - z_\mathrm{lo})$ [1/s] (its $z$ set to 0;
    /// zero without walls).
    pub shear_rate: DVec3,
    /// Largest contact overlap relative to the smaller radius of its pair, $\xi/\min(R_i,
    /// R_j)$, among the pairs of the contact part (0 without contacts).
    pub max_relative_overlap: f64,
    /// Number of user force fields whose forces are in no part.
    pub omitted_force_fields: usize,
}

impl StressReport {
    /// $(\sigma_{xz}, \sigma_{yz}, \sigma_{zz})$ \[Pa\] of all parts together: exact for every
    /// boundary, comparable with `WallReport::fluid_stress`.
    pub fn z_column(&self) -> DVec3 {
        self.kinetic.z_axis
            + self.contact.z_axis
            + self.magnetic.z_column()
            + self.drag.z_column()
            + self.solvent.z_axis
    }

    /// The shear stress $\tau = \sigma_{xz}$ \[Pa\] of all parts together.
    pub fn shear_stress(&self) -> f64 {
        self.z_column().x
    }

    /// The in-plane block $\sigma_{\alpha\beta}$, $\alpha, \beta\in\\{x, y\\}$ \[Pa\], of all parts
    /// together: every part has one under every magnetic boundary (see the
    /// [module docs](self) and [`PartialStress::in_plane`]); `None` only for a magnetic
    /// operator without a lattice virial under a periodic boundary (a user's method).
    pub fn total_in_plane(&self) -> Option<DMat2> {
        let block = |m: DMat3| DMat2::from_cols(m.x_axis.truncate(), m.y_axis.truncate());
        Some(
            block(self.kinetic + self.contact + self.solvent)
                + self.magnetic.in_plane()?
                + self.drag.in_plane()?,
        )
    }

    /// The normal stress differences $(N_1, N_2) = (\sigma_{xx} - \sigma_{zz},
    /// \sigma_{zz} - \sigma_{yy})$ \[Pa\] of all parts together (shear along $x$, gradient
    /// along $z$), where [`total_in_plane`](Self::total_in_plane) is defined.
    pub fn normal_stress_differences(&self) -> Option<(f64, f64)> {
        let b = self.total_in_plane()?;
        let zz = self.z_column().z;
        Some((b.x_axis.x - zz, zz - b.y_axis.y))
    }

    /// The whole tensor \[Pa\], all parts, where every part has one (see
    /// [`PartialStress::tensor`]); `None` otherwise.
    pub fn total(&self) -> Option<DMat3> {
        Some(
            self.kinetic
                + self.contact
                + self.magnetic.tensor()?
                + self.drag.tensor()?
                + self.solvent,
        )
    }
}
