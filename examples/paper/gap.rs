//! Stage `gap`: the gap to measured fluids with soft and with rigid contacts (issue 12,
//! item 4).
//!
//! Fig. 7's low-field susceptibility (Eq. 29) measured twice on relaxed samples: once
//! relaxed with the softened Hertz contacts ([`Contacts::Soft`], overlaps of 0.2-0.3 R) and
//! once with rigid contacts ([`Contacts::Rigid`], overlaps below the tolerance, $10^{-3}$ R
//! unless `--rigid-tolerance` says otherwise), whatever
//! `--contacts` says; both converted to the intrinsic
//! $\chi_\mathrm{eff} = \chi_\mathrm{MRF}/(1 - N_d\chi_\mathrm{MRF})$ of the run's magnetic
//! boundary ($N_d$ from [`super::suspension::demag`]: 1/3 open cube, 0 between ideal poles)
//! and set against Carlson (2005)'s measured $\chi_\mathrm{eff} = 20.95\,\phi^{1.133}$
//! ([`super::inverse::carlson_chi`]). For the first sample of each scheme and volume
//! fraction also the model's ceiling, $\chi_\mathrm{eff}$ at
//! $\chi_\mathrm{mat} = 10^5$ ($\beta \to 1$).
//!
//! The volume fractions are Fig. 7's plus the inverse fit's $\phi = 0.32$, with the seeds of
//! those stages (Fig. 7: $0, 1, \dots$; inverse: $1, 2, \dots$), so that in one run the
//! samples of `fig7` and `inverse` are reused (the sample cache is keyed by the contact
//! scheme) and only the other scheme's samples are relaxed here. Quick mode takes one seed.
//! Every sample's largest and mean overlap is in the CSV.
//!
//! Files: `gap_chi_vs_phi.csv`, `gap_chi_vs_phi.svg`.

use std::error::Error;
use std::time::Instant;

use super::fig1::CHI_MAT;
use super::inverse::{carlson_chi, BRACKET, PHI as PHI_INVERSE};
use super::plot::{Axis, Legend, LineStyle, Marker, Plot, Series};
use super::structure::Contacts;
use super::suspension::{
    beta, boundary, chi_mrf_with, contacts, demag, intrinsic, iron, material, maxwell_garnett,
    mean_std, overlap_text, overlaps_seen, rigid_tolerance, sample, seed_count, set_contacts, PHIS,
};
use super::{Config, Output, Structure};
use mrfluid::io::CsvWriter;
use mrfluid::near_contact::NearContact;
use mrfluid::MagneticBoundary;

/// $\chi$ of one volume fraction and contact scheme over its seeds.
#[derive(Debug, Clone)]
pub struct GapPoint {
    /// Volume fraction.
    pub phi: f64,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// Apparent $\chi_\mathrm{MRF}$ (Eq. 29) per seed at $\chi_\mathrm{mat} = 5.7$.
    pub chi: Vec<f64>,
    /// Mean and standard deviation over seeds of the intrinsic $\chi_\mathrm{eff}$.
    pub eff: (f64, f64),
    /// Intrinsic $\chi_\mathrm{eff}$ of the first seed at $\chi_\mathrm{mat} = 10^5$.
    pub ceiling: f64,
    /// (largest, mean) contact overlap per seed, fractions of the radius.
    pub overlaps: Vec<(f64, f64)>,
    /// Aligned-contact fraction per seed.
    pub aligned: Vec<f64>,
    /// Apparent $\chi_\mathrm{MRF}$ per seed with the near-contact correction
    /// ([`NEAR_CUTOFF`]) in the solve, same samples.
    pub chi_near: Vec<f64>,
    /// Mean and standard deviation over seeds of the intrinsic $\chi_\mathrm{eff}$ with
    /// the correction.
    pub eff_near: (f64, f64),
}

/// Gap cut-off of the near-contact correction in the stage, in radii (exact two-sphere
/// coupling up to half of it, blended to the dipole coupling beyond).
pub const NEAR_CUTOFF: f64 = 1.0;

/// The volume fractions of the stage with their seeds: Fig. 7's [`PHIS`] with seeds
/// `0..k`, and the inverse fit's [`PHI_INVERSE`] with seeds `1..=k`, `k` seeds each.
pub fn phis_and_seeds(k: u64) -> Vec<(f64, Vec<u64>)> {
    let mut v: Vec<(f64, Vec<u64>)> = PHIS.iter().map(|&p| (p, (0..k).collect())).collect();
    v.push((PHI_INVERSE, (1..=k).collect()));
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

/// The points of `scheme` for [`phis_and_seeds`], samples of `n` spheres of `structure`;
/// the contact scheme of the run is restored afterwards (also on error).
///
/// # Errors
/// A sample or a solve failed.
pub fn points(
    structure: Structure,
    scheme: Contacts,
    n: usize,
    k: u64,
) -> Result<Vec<GapPoint>, Box<dyn Error>> {
    let old = contacts();
    set_contacts(scheme);
    let result = points_now(structure, n, k);
    set_contacts(old);
    result
}

fn points_now(structure: Structure, n: usize, k: u64) -> Result<Vec<GapPoint>, Box<dyn Error>> {
    let iron = iron()?;
    let period = |s: &super::structure::Sample| {
        (boundary() != MagneticBoundary::Open).then(|| s.volume.cbrt())
    };
    let mut out = Vec::new();
    for (phi, seeds) in phis_and_seeds(k) {
        let mut p = GapPoint {
            phi,
            seeds: seeds.clone(),
            chi: Vec::new(),
            eff: (0.0, 0.0),
            ceiling: f64::NAN,
            overlaps: Vec::new(),
            aligned: Vec::new(),
            chi_near: Vec::new(),
            eff_near: (0.0, 0.0),
        };
        for (i, &seed) in seeds.iter().enumerate() {
            let s = sample(structure, n, phi, seed)?;
            p.chi.push(chi_mrf_with(&s, iron.clone(), None)?);
            p.chi_near.push(chi_mrf_with(
                &s,
                iron.clone(),
                Some(NearContact::new(NEAR_CUTOFF)?),
            )?);
            p.overlaps.push(overlaps_seen(&s));
            p.aligned.push(s.aligned_fraction_in(period(&s)));
            if i == 0 {
                p.ceiling = intrinsic(chi_mrf_with(&s, material(BRACKET.1)?, None)?, demag());
            }
        }
        let eff: Vec<f64> = p.chi.iter().map(|&c| intrinsic(c, demag())).collect();
        p.eff = mean_std(&eff);
        let eff: Vec<f64> = p.chi_near.iter().map(|&c| intrinsic(c, demag())).collect();
        p.eff_near = mean_std(&eff);
        out.push(p);
    }
    Ok(out)
}

/// Largest of the largest overlaps and mean of the mean overlaps of `p`'s seeds.
fn overlap_summary(p: &GapPoint) -> (f64, f64) {
    let largest = p
        .overlaps
        .iter()
        .map(|o| o.0)
        .fold(f64::NEG_INFINITY, f64::max);
    let mean = p.overlaps.iter().map(|o| o.1).sum::<f64>() / p.overlaps.len() as f64;
    (largest, mean)
}

/// The stage.
pub fn run(cfg: &Config, out: &mut Output) -> Result<(), Box<dyn Error>> {
    if cfg.structure == Structure::Random {
        out.row(
            "soft vs rigid contacts",
            "not compared: the random structure has no DEM contacts",
            "",
        );
        return Ok(());
    }
    let n = cfg.pick(800, 2_000, 20_000);
    let k = cfg.pick(1, seed_count(cfg), seed_count(cfg));
    let mut runs = Vec::new();
    for scheme in [Contacts::Soft, Contacts::Rigid] {
        let t = Instant::now();
        let pts = points(cfg.structure, scheme, n, k)?;
        println!(
            "      {scheme}: {} volume fractions x {k} seeds, N = {n}, {:.1} s",
            pts.len(),
            t.elapsed().as_secs_f64()
        );
        runs.push((scheme, pts));
    }
    let (soft, rigid) = (&runs[0].1, &runs[1].1);
    let b = beta(CHI_MAT);

    let eff_label = |s: &str| format!("chi_eff {s} mean (N_d = {})", demag());
    let header = [
        "phi".to_string(),
        "seeds".into(),
        eff_label("soft"),
        "chi_eff soft std".into(),
        eff_label("rigid"),
        "chi_eff rigid std".into(),
        "chi_MRF soft mean (Eq. 29)".into(),
        "chi_MRF rigid mean (Eq. 29)".into(),
        "ceiling chi_eff soft (chi_mat = 1e5, first seed)".into(),
        "ceiling chi_eff rigid (chi_mat = 1e5, first seed)".into(),
        "Carlson (2005) chi_eff 20.95 phi^1.133".into(),
        "Maxwell-Garnett chi_eff".into(),
        "largest overlap soft [R]".into(),
        "mean overlap soft [R]".into(),
        "largest overlap rigid [R]".into(),
        "mean overlap rigid [R]".into(),
        "aligned-contact fraction soft".into(),
        "aligned-contact fraction rigid".into(),
        "chi_eff soft with near-contact correction mean".into(),
        "chi_eff rigid with near-contact correction mean".into(),
        "chi_eff rigid with near-contact correction std".into(),
    ];
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = CsvWriter::create(out.path("gap_chi_vs_phi.csv"), &header)?;
    for (s, r) in soft.iter().zip(rigid) {
        let (so, ro) = (overlap_summary(s), overlap_summary(r));
        csv.write_row(&[
            s.phi,
            s.seeds.len() as f64,
            s.eff.0,
            s.eff.1,
            r.eff.0,
            r.eff.1,
            mean_std(&s.chi).0,
            mean_std(&r.chi).0,
            s.ceiling,
            r.ceiling,
            carlson_chi(s.phi),
            maxwell_garnett(s.phi, b),
            so.0,
            so.1,
            ro.0,
            ro.1,
            mean_std(&s.aligned).0,
            mean_std(&r.aligned).0,
            s.eff_near.0,
            r.eff_near.0,
            r.eff_near.1,
        ])?;
    }
    csv.flush()?;

    let grid: Vec<f64> = (1..=80).map(|i| 0.4 * i as f64 / 80.0).collect();
    let curve = |f: &dyn Fn(f64) -> f64| grid.iter().map(|&p| (p, f(p))).collect::<Vec<_>>();
    let eff_points = |pts: &[GapPoint]| pts.iter().map(|p| (p.phi, p.eff.0)).collect::<Vec<_>>();
    let errors = |pts: &[GapPoint]| pts.iter().map(|p| p.eff.1).collect::<Vec<_>>();
    let ceiling = |pts: &[GapPoint]| pts.iter().map(|p| (p.phi, p.ceiling)).collect::<Vec<_>>();
    let max_overlap = |pts: &[GapPoint]| {
        pts.iter()
            .map(|p| overlap_summary(p).0)
            .fold(f64::NEG_INFINITY, f64::max)
    };
    Plot::new(
        format!(
            "Intrinsic χ_eff vs φ: soft vs rigid contacts vs Carlson (2005) (χ_mat = 5.7, N = {n}, \
             {k} seeds, {} boundary)",
            boundary()
        ),
        Axis::linear("volume fraction φ").range(0.0, 0.4),
        Axis::log("intrinsic susceptibility χ_eff").range(0.05, 10.0),
    )
    .legend(Legend::LowerRight)
    .size(900, 640)
    .series(
        Series::line(
            "Carlson (2005), measured: 20.95 φ^{1.133}",
            curve(&carlson_chi),
        )
        .color(5)
        .width(2),
    )
    .series(
        Series::scatter(
            format!(
                "relaxed, soft Hertz contacts (largest overlap {} R), mean ± std",
                overlap_text(max_overlap(soft))
            ),
            eff_points(soft),
        )
        .y_errors(errors(soft))
        .color(0),
    )
    .series(
        Series::scatter(
            format!(
                "relaxed, rigid contacts (largest overlap {} R), mean ± std",
                overlap_text(max_overlap(rigid))
            ),
            eff_points(rigid),
        )
        .y_errors(errors(rigid))
        .marker(Marker::Square)
        .color(1),
    )
    .series(
        Series::scatter(
            format!("relaxed, rigid contacts, near-contact correction (gap < {NEAR_CUTOFF} R)"),
            rigid
                .iter()
                .map(|p| (p.phi, p.eff_near.0))
                .collect::<Vec<_>>(),
        )
        .y_errors(rigid.iter().map(|p| p.eff_near.1).collect::<Vec<_>>())
        .marker(Marker::Triangle)
        .color(2),
    )
    .series(
        Series::line("ceiling χ_mat = 10⁵, soft (first seed)", ceiling(soft))
            .marker(Marker::Triangle)
            .style(LineStyle::Dotted)
            .color(0)
            .width(1),
    )
    .series(
        Series::line("ceiling χ_mat = 10⁵, rigid (first seed)", ceiling(rigid))
            .marker(Marker::Triangle)
            .style(LineStyle::Dotted)
            .color(1)
            .width(1),
    )
    .series(
        Series::line("Maxwell-Garnett χ_eff", curve(&|p| maxwell_garnett(p, b)))
            .color(7)
            .style(LineStyle::Dashed),
    )
    .save_svg(&out.path("gap_chi_vs_phi.svg"))?;

    for (s, r) in soft.iter().zip(rigid) {
        if ![0.05, 0.20, PHI_INVERSE, 0.35].contains(&s.phi) {
            continue;
        }
        let c = carlson_chi(s.phi);
        let (so, ro) = (overlap_summary(s), overlap_summary(r));
        out.row(
            format!(
                "phi = {:.2}: chi_eff soft / rigid (Carlson / chi_eff); ceiling soft / rigid",
                s.phi
            ),
            format!(
                "{:.3} / {:.3} ({:.2} / {:.2}); {:.3} / {:.3}",
                s.eff.0,
                r.eff.0,
                c / s.eff.0,
                c / r.eff.0,
                s.ceiling,
                r.ceiling
            ),
            format!("Carlson (2005) {c:.2}"),
        );
        out.row(
            format!(
                "phi = {:.2}: chi_eff with the near-contact correction, soft / rigid (Carlson / rigid)",
                s.phi
            ),
            format!(
                "{:.3} / {:.3} ({:.2})",
                s.eff_near.0,
                r.eff_near.0,
                c / r.eff_near.0
            ),
            format!("gap cut-off {NEAR_CUTOFF} R"),
        );
        out.row(
            format!("phi = {:.2}: largest / mean overlap soft; rigid [R]", s.phi),
            format!(
                "{} / {}; {} / {}",
                overlap_text(so.0),
                overlap_text(so.1),
                overlap_text(ro.0),
                overlap_text(ro.1)
            ),
            format!("rigid: below {:.0e} R", rigid_tolerance()),
        );
    }
    Ok(())
}
