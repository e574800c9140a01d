//! Fully periodic (3D Ewald) dipole sums.

pub(crate) mod pme;
