//! Stage `fig2`: the paper's Fig. 2, the "measured" field of the MRF as a function of the
//! measuring position.
//!
//! $B_{\mathrm{measured},z} - B_{\mathrm{applied},z}$ (Eq. 18 without the division by
//! $\mu_0$) on lines $y = 0$, $z = z_0$, averaged over $x$ across the disc's diameter, for
//! $z_0$ through the fluid and up to twice its thickness beyond; the disc sample of
//! [`super::disc`] at the three fields of Table 1. Points inside a sphere are left out of the
//! average (the field is measured in the carrier fluid; inside a sphere the point-dipole
//! field is not the physical field).
//!
//! Inside the fluid a line average is dominated by the few spheres the line passes close
//! to (the field at a sphere's pole is $\tfrac23\mu_0 M$, hundreds of mT), so it is noisy. The
//! dashed curves average instead over the whole cross-section of the disc (a square grid
//! clipped to $x^2 + y^2 < R^2$), on a coarser set of $z_0$.
//!
//! Files: `fig2_local_field.csv` (line averages), `fig2_local_field_plane.csv` (area
//! averages), `fig2_local_field.svg`.

use std::error::Error;

use mrfluid::glam::DVec3;

use super::disc::{disc, DiscRun, HALF_THICKNESS};
use super::plot::{Axis, Legend, LineStyle, Plot, Series};
use super::{Config, Output};
use mrfluid::io::CsvWriter;

/// The averaged profile of one field.
#[derive(Debug, Clone)]
pub struct Profile {
    /// Applied field \[T\].
    pub b: f64,
    /// $\langle B_z - B_{\mathrm{applied},z}\rangle_x$ \[T\] at each $z_0$.
    pub delta_bz: Vec<f64>,
}

/// Averages $B_z - B_{\mathrm{applied},z}$ over the points `plane(z0)` at each $z_0$ in `z0`
/// \[m\], skipping points inside spheres.
fn averages(run: &DiscRun, z0: &[f64], plane: impl Fn(f64) -> Vec<DVec3>) -> Vec<Profile> {
    let a = run.sample.radius;
    let mut out: Vec<Profile> = run
        .fields
        .iter()
        .map(|f| Profile {
            b: f.b,
            delta_bz: Vec::with_capacity(z0.len()),
        })
        .collect();
    for &z in z0 {
        // The spheres that the plane z = z0 cuts.
        let near: Vec<DVec3> = run
            .sample
            .positions
            .iter()
            .copied()
            .filter(|p| (p.z - z).abs() < a)
            .collect();
        let points: Vec<DVec3> = plane(z)
            .into_iter()
            .filter(|p| near.iter().all(|c| c.distance_squared(*p) > a * a))
            .collect();
        for (f, prof) in run.fields.iter().zip(out.iter_mut()) {
            let b0 = f.system.applied_field();
            let sum: f64 = points.iter().map(|p| (f.system.field_at(*p) - b0).z).sum();
            prof.delta_bz.push(if points.is_empty() {
                f64::NAN
            } else {
                sum / points.len() as f64
            });
        }
    }
    out
}

/// Averages $B_z - B_{\mathrm{applied},z}$ over an `n x n` grid clipped to the disc's
/// cross-section, at each $z_0$ in `z0` \[m\], skipping points inside spheres.
pub fn plane_profiles(run: &DiscRun, z0: &[f64], n: usize) -> Vec<Profile> {
    let r = run.params.disc_radius;
    let c: Vec<f64> = (0..n)
        .map(|i| -r + 2.0 * r * (i as f64 + 0.5) / n as f64)
        .collect();
    averages(run, z0, |z| {
        let mut pts = Vec::with_capacity(n * n);
        for &x in &c {
            for &y in &c {
                if x * x + y * y < r * r {
                    pts.push(DVec3::new(x, y, z));
                }
            }
        }
        pts
    })
}

/// Averages $B_z - B_{\mathrm{applied},z}$ over `nx` points in $x \in [-R, R]$ at $y = 0$
/// for each $z_0$ in `z0` \[m\], skipping points inside spheres.
pub fn profiles(run: &DiscRun, z0: &[f64], nx: usize) -> Vec<Profile> {
    let r = run.params.disc_radius;
    let xs: Vec<f64> = (0..nx)
        .map(|i| -r + 2.0 * r * (i as f64 + 0.5) / nx as f64)
        .collect();
    averages(run, z0, |z| {
        xs.iter().map(|&x| DVec3::new(x, 0.0, z)).collect()
    })
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let run = disc(cfg)?;
    let nz = cfg.pick(121, 241, 401);
    let nx = cfg.pick(81, 201, 401);
    let t = 2.0 * HALF_THICKNESS;
    let z0: Vec<f64> = (0..nz)
        .map(|i| -2.5 * t + 5.0 * t * i as f64 / (nz - 1) as f64)
        .collect();
    let prof = profiles(&run, &z0, nx);
    let nz_plane = cfg.pick(41, 61, 121);
    let z_plane: Vec<f64> = (0..nz_plane)
        .map(|i| -2.5 * t + 5.0 * t * i as f64 / (nz_plane - 1) as f64)
        .collect();
    let plane = plane_profiles(&run, &z_plane, cfg.pick(32, 48, 96));

    let mut header = vec!["z0 [um]".to_string()];
    for p in &prof {
        header.push(format!("<B_z - B_applied> at {} T [mT]", p.b));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig2_local_field.csv"), &header)?;
    for (i, z) in z0.iter().enumerate() {
        let mut row = vec![z * 1e6];
        row.extend(prof.iter().map(|p| p.delta_bz[i] * 1e3));
        csv.write_row(&row)?;
    }
    csv.flush()?;
    let mut header = vec!["z0 [um]".to_string()];
    for p in &plane {
        header.push(format!(
            "<B_z - B_applied> over the disc area at {} T [mT]",
            p.b
        ));
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("fig2_local_field_plane.csv"), &header)?;
    for (i, z) in z_plane.iter().enumerate() {
        let mut row = vec![z * 1e6];
        row.extend(plane.iter().map(|p| p.delta_bz[i] * 1e3));
        csv.write_row(&row)?;
    }
    csv.flush()?;

    // The y range shows every value of both kinds of curve, the negative spikes too.
    let (ymin, ymax) = prof
        .iter()
        .chain(&plane)
        .flat_map(|p| p.delta_bz.iter())
        .filter(|v| v.is_finite())
        .fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    let pad = 0.04 * (ymax - ymin) * 1e3;
    let (ymin, ymax) = (ymin * 1e3 - pad, ymax * 1e3 + pad);
    let mut plot = Plot::new(
        format!(
            "Fig. 2: field of the MRF at y = 0, averaged over x (N = {}, φ = {:.3})",
            run.sample.len(),
            run.sample.phi()
        ),
        Axis::linear("measuring position z₀ [µm]"),
        Axis::linear("⟨B_z − B_applied⟩ [mT]").range(ymin, ymax),
    )
    .legend(Legend::UpperLeft)
    .size(900, 600);
    for (k, p) in prof.iter().enumerate() {
        plot.push(
            Series::line(
                format!("μ₀H = {} T, on the line y = 0", p.b),
                z0.iter()
                    .zip(&p.delta_bz)
                    .map(|(z, v)| (z * 1e6, v * 1e3))
                    .collect(),
            )
            .color(k)
            .width(1),
        );
        plot.push(
            Series::line(
                format!("μ₀H = {} T, average over the disc area", p.b),
                z_plane
                    .iter()
                    .zip(&plane[k].delta_bz)
                    .map(|(z, v)| (z * 1e6, v * 1e3))
                    .collect(),
            )
            .color(k)
            .style(LineStyle::Dashed)
            .width(3),
        );
    }
    for (k, zw) in [-HALF_THICKNESS, HALF_THICKNESS].iter().enumerate() {
        plot.push(
            Series::line(
                if k == 0 {
                    "discs at z = ±37.5 µm"
                } else {
                    ""
                },
                vec![(zw * 1e6, ymin), (zw * 1e6, ymax)],
            )
            .color(7)
            .style(LineStyle::Dotted)
            .width(2),
        );
    }
    plot.save_svg(&out.path("fig2_local_field.svg"))?;

    let at = |z0: &[f64], z: f64| {
        z0.iter()
            .enumerate()
            .min_by(|a, b| (a.1 - z).abs().total_cmp(&(b.1 - z).abs()))
            .map_or(0, |(i, _)| i)
    };
    let (i0, i_out) = (at(&z0, 0.0), at(&z0, 2.0 * t));
    let (j0, j_out) = (at(&z_plane, 0.0), at(&z_plane, 2.0 * t));
    for (p, q) in prof.iter().zip(&plane) {
        out.row(
            format!(
                "<B_z - B_applied> at {} T, z0 = 0 / 150 um [mT]: line; disc area",
                p.b
            ),
            format!(
                "{:.3} / {:.4}; {:.3} / {:.4}",
                p.delta_bz[i0] * 1e3,
                p.delta_bz[i_out] * 1e3,
                q.delta_bz[j0] * 1e3,
                q.delta_bz[j_out] * 1e3
            ),
            "paper: depends strongly on z0 (Fig. 2)",
        );
    }
    Ok(())
}
