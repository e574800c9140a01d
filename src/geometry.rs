//! The simulation box: periodic in x and y, bounded in z by two walls (paper Sec. 2), or
//! fully open (an isolated cluster).
//!
//! The box sets contacts, drag and position wrapping. The magnetic sums follow the
//! system's [`MagneticBoundary`](crate::MagneticBoundary): laterally periodic by default in
//! a periodic box, open (over the particles only) on request or in an open box.

use glam::DVec3;

use crate::error::ParameterError;

/// Box geometry and boundary conditions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBox {
    lo: DVec3,
    hi: DVec3,
    periodic_xy: bool,
    walls: bool,
}

impl SimBox {
    /// An unbounded, non-periodic box (no walls, no wrapping).
    pub const OPEN: Self = Self {
        lo: DVec3::splat(f64::NEG_INFINITY),
        hi: DVec3::splat(f64::INFINITY),
        periodic_xy: false,
        walls: false,
    };

    /// An unbounded, non-periodic box (no walls, no wrapping).
    pub fn open() -> Self {
        Self::OPEN
    }

    /// A slab periodic in x on `[0, lx)` and in y on `[0, ly)`, bounded by walls at
    /// `z_lo < z_hi` \[m\].
    ///
    /// # Errors
    /// [`ParameterError::NotPositive`] for non-positive or non-finite lengths, or
    /// `z_hi <= z_lo`.
    pub fn slab(lx: f64, ly: f64, z_lo: f64, z_hi: f64) -> Result<Self, ParameterError> {
        for (name, v) in [
            ("box length lx [m]", lx),
            ("box length ly [m]", ly),
            ("gap z_hi - z_lo [m]", z_hi - z_lo),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ParameterError::NotPositive { name, value: v });
            }
        }
        if !z_lo.is_finite() {
            return Err(ParameterError::NotFinite {
                name: "z_lo [m]",
                value: z_lo,
            });
        }
        Ok(Self {
            lo: DVec3::new(0.0, 0.0, z_lo),
            hi: DVec3::new(lx, ly, z_hi),
            periodic_xy: true,
            walls: true,
        })
    }

    /// Lower corner \[m\] (`-inf` where unbounded).
    pub fn lo(&self) -> DVec3 {
        self.lo
    }

    /// Upper corner \[m\] (`+inf` where unbounded).
    pub fn hi(&self) -> DVec3 {
        self.hi
    }

    /// Whether x and y are periodic.
    pub fn is_periodic_xy(&self) -> bool {
        self.periodic_xy
    }

    /// Whether z is bounded by walls.
    pub fn has_walls(&self) -> bool {
        self.walls
    }

    /// Minimum-image convention for a separation vector \[m\].
    ///
    /// Components already within half a period are returned unchanged without a division
    /// or rounding (the common case in pair loops; `f64::round` is a library call on
    /// baseline x86-64).
    #[inline]
    pub fn minimum_image(&self, mut d: DVec3) -> DVec3 {
        if self.periodic_xy {
            let l = self.hi - self.lo;
            if !(d.x.abs() < 0.5 * l.x) {
                d.x -= l.x * (d.x / l.x).round();
            }
            if !(d.y.abs() < 0.5 * l.y) {
                d.y -= l.y * (d.y / l.y).round();
            }
        }
        d
    }

    /// Edge lengths `hi - lo` \[m\]: $(l_x, l_y, z_\mathrm{hi} - z_\mathrm{lo})$ for a slab,
    /// infinite for an open box.
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let b = SimBox::slab(4e-6, 5e-6, -1e-6, 2e-6)?;
    /// assert_eq!(b.lengths(), DVec3::new(4e-6, 5e-6, 3e-6));
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn lengths(&self) -> DVec3 {
        self.hi - self.lo
    }

    /// The periodic lengths $(l_x, l_y)$ \[m\], or `None` when x and y are not periodic.
    pub fn periodic_lengths(&self) -> Option<(f64, f64)> {
        self.periodic_xy
            .then_some((self.hi.x - self.lo.x, self.hi.y - self.lo.y))
    }

    /// z of the lower wall \[m\] (`-inf` without walls).
    pub fn z_lo(&self) -> f64 {
        self.lo.z
    }

    /// z of the upper wall \[m\] (`+inf` without walls).
    pub fn z_hi(&self) -> f64 {
        self.hi.z
    }

    /// Wall gap $z_\mathrm{hi} - z_\mathrm{lo}$ \[m\] (infinite without walls).
    pub fn gap(&self) -> f64 {
        self.hi.z - self.lo.z
    }

    /// Area of one wall, $A = l_x l_y$ \[m²\], or `None` for an open box.
    ///
    /// ```
    /// use mrfluid::SimBox;
    /// let b = SimBox::slab(4e-6, 5e-6, 0.0, 2e-6)?;
    /// assert!((b.wall_area().unwrap() - 2e-11).abs() < 1e-26);
    /// assert_eq!(SimBox::open().wall_area(), None);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn wall_area(&self) -> Option<f64> {
        self.periodic_lengths().map(|(lx, ly)| lx * ly)
    }

    /// Volume between the walls, $V = l_x l_y (z_\mathrm{hi} - z_\mathrm{lo})$ \[m³\], or
    /// `None` for an open box. The volume fraction of $N$ spheres of radius $R$ is
    /// $\phi = N\\,\tfrac43\pi R^3 / V$.
    pub fn volume(&self) -> Option<f64> {
        if self.walls {
            self.wall_area().map(|a| a * self.gap())
        } else {
            None
        }
    }

    /// Whether the point `p` \[m\] is finite and between the walls,
    /// $z_\mathrm{lo} \le z \le z_\mathrm{hi}$ (x and y are periodic, so any value is
    /// inside). Every finite point is inside an open box.
    pub fn contains(&self, p: DVec3) -> bool {
        p.is_finite() && (!self.walls || (p.z >= self.lo.z && p.z <= self.hi.z))
    }

    /// Whether a sphere of radius `radius` \[m\] centred at `p` \[m\] fits between the
    /// walls: $z_\mathrm{lo} + R \le z \le z_\mathrm{hi} - R$.
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let b = SimBox::slab(4e-6, 4e-6, 0.0, 2e-6)?;
    /// assert!(b.contains_sphere(DVec3::new(9e-6, -3e-6, 0.5e-6), 0.5e-6));
    /// assert!(!b.contains_sphere(DVec3::new(1e-6, 1e-6, 0.4e-6), 0.5e-6));
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    pub fn contains_sphere(&self, p: DVec3, radius: f64) -> bool {
        p.is_finite()
            && radius.is_finite()
            && (!self.walls || (p.z - radius >= self.lo.z && p.z + radius <= self.hi.z))
    }

    /// Distances \[m\] of `p` from the lower and the upper wall, $(z - z_\mathrm{lo},
    /// z_\mathrm{hi} - z)$ (infinite without walls; negative outside).
    pub fn wall_distances(&self, p: DVec3) -> (f64, f64) {
        (p.z - self.lo.z, self.hi.z - p.z)
    }

    /// Minimum-image separation $\mathbf r_i - \mathbf r_j$ \[m\] of two positions \[m\].
    ///
    /// ```
    /// use mrfluid::{glam::DVec3, SimBox};
    /// let b = SimBox::slab(10e-6, 10e-6, 0.0, 5e-6)?;
    /// // two points near opposite x faces are 1 um apart through the face
    /// let d = b.separation(DVec3::new(0.5e-6, 1e-6, 1e-6), DVec3::new(9.5e-6, 1e-6, 1e-6));
    /// assert!((d.x - 1e-6).abs() < 1e-18);
    /// # Ok::<(), mrfluid::ParameterError>(())
    /// ```
    #[inline]
    pub fn separation(&self, r_i: DVec3, r_j: DVec3) -> DVec3 {
        self.minimum_image(r_i - r_j)
    }

    /// Wraps every position \[m\] into the periodic directions, in place.
    pub fn wrap_all(&self, positions: &mut [DVec3]) {
        if self.periodic_xy {
            for p in positions {
                *p = self.wrap(*p);
            }
        }
    }

    /// Wraps a position into the periodic directions.
    #[inline]
    pub fn wrap(&self, mut p: DVec3) -> DVec3 {
        if self.periodic_xy {
            let l = self.hi - self.lo;
            p.x = self.lo.x + (p.x - self.lo.x).rem_euclid(l.x);
            p.y = self.lo.y + (p.y - self.lo.y).rem_euclid(l.y);
        }
        p
    }
}

impl Default for SimBox {
    fn default() -> Self {
        Self::open()
    }
}
