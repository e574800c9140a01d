//! Reciprocal-space part of the dipolar Ewald sum by the plain sum over wave vectors: the
//! reference the particle-mesh method is checked against ($O(N N_k)$).
//!
//! $$ \mathbf H_\mathrm{rec}(\mathbf r) = -\frac{1}{V}\sum_{\mathbf k\ne0}
//!    \frac{e^{-k^2/4\alpha^2}}{k^2}\\,\mathbf k\\,\operatorname{Re}\big[(\mathbf k\cdot\mathbf S(\mathbf k))
//!    e^{i\mathbf k\cdot\mathbf r}\big],\qquad
//!    \mathbf S(\mathbf k) = \sum_j\mathbf m_j e^{-i\mathbf k\cdot\mathbf r_j}, $$
//! with $\mathbf k = 2\pi(n_1/L_x, n_2/L_y, n_3/L_z)$ and no $\mathbf k = 0$ term (metallic,
//! "tinfoil", boundary at infinity).

use glam::{DMat3, DVec3};

use std::f64::consts::PI;

/// Plain Ewald wave-vector sum over a fully periodic box.
#[derive(Debug, Clone)]
pub(crate) struct KSpace {
    /// Wave vectors of one half space with their weight $2 e^{-k^2/4\alpha^2}/(V k^2)$.
    ks: Vec<(DVec3, f64)>,
    /// $\mathbf k\cdot\mathbf S(\mathbf k)$ per wave vector (re, im).
    ks_dot_s: Vec<(f64, f64)>,
}

impl KSpace {
    /// All wave vectors with $e^{-k^2/4\alpha^2} > $ `tolerance`.
    pub(crate) fn new(lengths: DVec3, alpha: f64, tolerance: f64) -> Self {
        let kmax = 2.0 * alpha * (-tolerance.ln()).sqrt();
        let nmax = [0, 1, 2].map(|a| (kmax * lengths[a] / (2.0 * PI)).ceil() as i64);
        let v = lengths.x * lengths.y * lengths.z;
        let mut ks = Vec::new();
        for n1 in 0..=nmax[0] {
            for n2 in -nmax[1]..=nmax[1] {
                for n3 in -nmax[2]..=nmax[2] {
                    // One of each pair k, -k.
                    if n1 == 0 && (n2 < 0 || (n2 == 0 && n3 <= 0)) {
                        continue;
                    }
                    let k = 2.0
                        * PI
                        * DVec3::new(
                            n1 as f64 / lengths.x,
                            n2 as f64 / lengths.y,
                            n3 as f64 / lengths.z,
                        );
                    let k2 = k.length_squared();
                    if k2 > kmax * kmax {
                        continue;
                    }
                    ks.push((k, 2.0 * (-k2 / (4.0 * alpha * alpha)).exp() / (v * k2)));
                }
            }
        }
        Self {
            ks,
            ks_dot_s: Vec::new(),
        }
    }

    /// Number of wave vectors kept (one per $\pm\mathbf k$ pair).
    pub(crate) fn len(&self) -> usize {
        self.ks.len()
    }

    /// Structure factors $\mathbf k\cdot\mathbf S(\mathbf k)$ of the sources.
    pub(crate) fn load(&mut self, positions: &[DVec3], moments: &[DVec3]) {
        self.ks_dot_s.clear();
        for &(k, _) in &self.ks {
            let (mut re, mut im) = (0.0, 0.0);
            for (&r, &m) in positions.iter().zip(moments) {
                let km = k.dot(m);
                let (s, c) = k.dot(r).sin_cos();
                re += km * c;
                im -= km * s;
            }
            self.ks_dot_s.push((re, im));
        }
    }

    /// $\mathbf H_\mathrm{rec}$ [A/m] at `p` and, with `grad`, $\nabla(\mathbf m\cdot\mathbf H_\mathrm{rec})$,
    /// from the sources of the last [`load`](Self::load) (self term included).
    pub(crate) fn at(&self, p: DVec3, m: DVec3, grad: bool) -> (DVec3, DVec3) {
        let mut h = DVec3::ZERO;
        let mut g = DVec3::ZERO;
        for (&(k, w), &(re, im)) in self.ks.iter().zip(&self.ks_dot_s) {
            let (s, c) = k.dot(p).sin_cos();
            // (re + i im)(c + i s)
            let real = re * c - im * s;
            h -= w * real * k;
            if grad {
                let imag = re * s + im * c;
                g += w * m.dot(k) * imag * k;
            }
        }
        (h, g)
    }
    /// The strain terms of the reciprocal energy of the last [`load`](Self::load):
    /// $\sum_{\mathbf k\ne0}\frac{e^{-k^2/4\alpha^2}}{Vk^2}|\mathbf k\cdot\mathbf S|^2$ (which is
    /// $2U_\mathrm{rec}/\mu_0$) and the tensor
    /// $\sum_{\mathbf k\ne0}\frac{e^{-k^2/4\alpha^2}}{Vk^2}|\mathbf k\cdot\mathbf S|^2\\,
    /// 2\mathbf k\otimes\mathbf k\\,(1/k^2 + 1/4\alpha^2)$ \[A² m\], both over all $\mathbf k$
    /// (each half-space vector stands for its partner); see `PeriodicSum::strain_derivative`.
    pub(crate) fn strain_terms(&self, alpha: f64) -> (f64, DMat3) {
        let mut e = 0.0;
        let mut t = DMat3::ZERO;
        let c = 1.0 / (4.0 * alpha * alpha);
        for (&(k, w), &(re, im)) in self.ks.iter().zip(&self.ks_dot_s) {
            let q = w * (re * re + im * im);
            e += q;
            let s = 2.0 * q * (1.0 / k.length_squared() + c);
            t += DMat3::from_cols(s * k.x * k, s * k.y * k, s * k.z * k);
        }
        (e, t)
    }
}
