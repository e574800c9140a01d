//! Stage `fig4`: the paper's Fig. 4, the scaled magnetization curve of the MRF at
//! $\phi = 0.35$ next to the single-sphere curve.
//!
//! The MRF: $M_\mathrm{MRF}/M_{S,\mathrm{MRF}} = \lvert\sum_i\mathbf m_i\rvert/\sum_i V_i M_S$
//! (Eq. 27) of the $\phi = 0.35$ sweep ([`super::suspension::sweeps`], cube sample, fields
//! 0-2 T). The sphere: $M/M_S$ of an isolated sphere, the root of Eq. 10
//! ([`mrfluid::Material::magnetization`]).
//!
//! In a cube (or sphere) of an *isotropic* random suspension, the Lorentz cavity field
//! $+M/3$ of the neighbours and the sample's demagnetizing field $-M/3$ nearly cancel, so the
//! local field is close to the applied one and the scaled curve is close to the single
//! sphere's. The paper's strong deviation comes from the DEM-relaxed structure (the default,
//! `--structure relaxed`): chains along the field, inside which each sphere sees an
//! enhanced field. For comparison the plot adds idealized straight chains of touching
//! spheres ([`super::structure::chains_cube`]) at the same $\phi$, clearly labelled.
//!
//! The stage also reports the structure of the sweep samples: the aligned-contact fraction
//! ([`super::structure::Sample::aligned_fraction`]) at $\phi = 0.05, 0.20, 0.35$, against a
//! random sample of the same size.
//!
//! Files: `fig4_scaled_magnetization.csv`, `fig4_scaled_magnetization.svg`.

use std::error::Error;

use mrfluid::io::CsvWriter;
use mrfluid::MU0;

use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::structure::{chains_cube, random_cube};
use super::suspension::{curve, iron, row_near, sweeps, SweepParams, B_MAX, PHIS, RADIUS};
use super::{Config, Output};

/// The volume fraction of Fig. 4.
pub const PHI: f64 = 0.35;

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    let all = sweeps(&SweepParams::for_config(cfg, &PHIS))?;
    let sweep = all
        .iter()
        .find(|s| (s.phi - PHI).abs() < 1e-12)
        .ok_or("no sweep at phi = 0.35")?;
    let iron = iron()?;
    let sphere = |b: f64| iron.magnetization(b / MU0) / iron.saturation();
    let params = SweepParams::for_config(cfg, &PHIS);
    let chains = chains_cube(params.n, PHI, RADIUS, 0)?;
    let chain_rows = curve(&chains, iron.clone(), &params.fields)?;
    println!(
        "      chains: N = {}, phi = {:.4}, {} fields",
        chains.len(),
        chains.phi(),
        chain_rows.len()
    );

    let mut csv = CsvWriter::create(
        out.path("fig4_scaled_magnetization.csv"),
        &[
            "mu0*H_applied [T]",
            "M_MRF/M_S,MRF (phi = 0.35, Eq. 27, run's structure)",
            "single sphere M/M_S (Eq. 10)",
            "idealized chains M/M_S (Eq. 27)",
        ],
    )?;
    for (r, c) in sweep.rows.iter().zip(&chain_rows) {
        csv.write_row(&[
            r.b_applied,
            r.scaled_magnetization,
            sphere(r.b_applied),
            c.scaled_magnetization,
        ])?;
    }
    csv.flush()?;

    let dense: Vec<(f64, f64)> = (0..=200)
        .map(|i| {
            let b = B_MAX * i as f64 / 200.0;
            (b, sphere(b))
        })
        .collect();
    Plot::new(
        format!(
            "Fig. 4: scaled magnetization, MRF at φ = 0.35 (N = {}) vs single sphere",
            sweep.n
        ),
        Axis::linear("μ₀H_applied [T]").range(0.0, B_MAX),
        Axis::linear("M / M_S").range(0.0, 1.05),
    )
    .legend(Legend::LowerRight)
    .series(
        Series::line(
            format!("MRF, φ = 0.35, {} (Eq. 27)", cfg.structure),
            sweep
                .rows
                .iter()
                .map(|r| (r.b_applied, r.scaled_magnetization))
                .collect(),
        )
        .marker(Marker::Circle)
        .color(0),
    )
    .series(
        Series::line(
            format!(
                "idealized straight chains along the field, φ = {:.3}",
                chains.phi()
            ),
            chain_rows
                .iter()
                .map(|r| (r.b_applied, r.scaled_magnetization))
                .collect(),
        )
        .marker(Marker::Triangle)
        .color(2),
    )
    .series(
        Series::line("single sphere (Eq. 10)", dense)
            .color(1)
            .style(LineStyle::Dashed),
    )
    .save_svg(&out.path("fig4_scaled_magnetization.svg"))?;

    for b in [0.14, 0.42, 1.4] {
        let r = row_near(&sweep.rows, b).ok_or("empty sweep")?;
        let c = row_near(&chain_rows, b).ok_or("empty sweep")?;
        out.row(
            format!(
                "M/M_S at {:.3} T: {} phi = 0.35 / straight chains / single sphere",
                r.b_applied, cfg.structure
            ),
            format!(
                "{:.4} / {:.4} / {:.4}",
                r.scaled_magnetization,
                c.scaled_magnetization,
                sphere(r.b_applied)
            ),
            "paper: the MRF curve deviates significantly from the sphere's",
        );
    }
    let mut ours = Vec::new();
    let mut random = Vec::new();
    for phi in [0.05, 0.20, 0.35] {
        let s = all
            .iter()
            .find(|s| (s.phi - phi).abs() < 1e-12)
            .ok_or("no sweep at this phi")?;
        ours.push(format!("{:.3}", s.aligned));
        random.push(format!(
            "{:.3}",
            random_cube(params.n, phi, RADIUS, params.seed)?.aligned_fraction()
        ));
    }
    out.row(
        format!(
            "aligned-contact fraction at phi = 0.05 / 0.20 / 0.35, {}",
            cfg.structure
        ),
        ours.join(" / "),
        format!(
            "random {}; straight chains {:.3}",
            random.join(" / "),
            chains.aligned_fraction()
        ),
    );
    Ok(())
}
