//! The cost of the near-contact correction (issue 12 item 3) on a self-consistent solve,
//! measured side by side in one run.
//!
//! ```text
//! cargo run --release --all-features --example near_contact_cost                 # N ~ 1e4, slab
//! cargo run --release --all-features --example near_contact_cost -- open         # open box, direct sum
//! cargo run --release --all-features --example near_contact_cost -- slab 3000 5 1e-4  # N, rounds, B [T]
//! ```
//! A random suspension (`random_suspension`, non-overlapping) at phi = 0.3 in a slab
//! between non-magnetic walls (magnetic boundary `Slab`, the default field method: the
//! particle-mesh Ewald sum at 1e-7) or the same spheres in an open box (the default field
//! method: the direct sum up to 2e4 particles). Iron (tanh law, chi = 5.7), B = 0.14 T (default),
//! Anderson at its default 1e-8, one thread. Each round solves from cold without and then
//! with the correction (cut-off 1 R); the medians of the CPU time (and wall time) per solve
//! and their ratio are printed, with the field evaluations of each and the number of
//! corrected pairs. The one-off table build (on the first corrected system) is timed
//! separately.

use std::error::Error;
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::near_contact::NearContact;
use mrfluid::scene::random_suspension;
use mrfluid::{FieldOperator, MagneticBoundary, Material, SimBox, System, Tanh, MU0};

/// An operator that sums nothing: wrapped, it leaves the correction's own cost.
#[derive(Debug)]
struct Nothing;

impl FieldOperator for Nothing {
    fn fields(&mut self, _: &[DVec3], _: &[DVec3], fields: &mut [DVec3]) {
        fields.fill(DVec3::ZERO);
    }
    fn fields_and_forces(
        &mut self,
        _: &[DVec3],
        _: &[DVec3],
        fields: &mut [DVec3],
        forces: &mut [DVec3],
    ) {
        fields.fill(DVec3::ZERO);
        forces.fill(DVec3::ZERO);
    }
    fn name(&self) -> &'static str {
        "nothing"
    }
}

#[path = "support/cputime.rs"]
mod cputime;
use cputime::cpu_seconds;

const RADIUS: f64 = 0.5e-6;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let open = args.first().is_some_and(|a| a == "open");
    let n_target: f64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(1e4);
    let rounds: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let b_z: f64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(0.14);
    let phi = 0.3;
    // slab 10 um thick, square in x, y, sized for about n_target spheres
    let gap = 10e-6;
    let v_p = 4.0 / 3.0 * std::f64::consts::PI * RADIUS.powi(3);
    let side = (n_target * v_p / (phi * gap)).sqrt();
    let pos = random_suspension(phi, RADIUS, side, side, 0.0, gap, 11)?;
    let n = pos.len();
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7)?, -1.0 / 3.0)?;
    let b = DVec3::new(0.0, 0.0, b_z);
    let build = |near: bool| {
        let mut builder = System::builder()
            .magnetic_particles(&pos, RADIUS, iron.clone())
            .applied_field(b)
            .threads(1);
        builder = if open {
            builder
                .fluid_volume(n as f64 * v_p / phi)
                .magnetic_boundary(MagneticBoundary::Open)
                .sim_box(SimBox::open())
        } else {
            builder.sim_box(SimBox::slab(side, side, 0.0, gap).expect("slab"))
        };
        if near {
            builder = builder.near_contact(NearContact::new(1.0).expect("cut-off"));
        }
        builder.build()
    };
    // close pairs (minimum image in x, y for the slab)
    let sb = if open {
        SimBox::open()
    } else {
        SimBox::slab(side, side, 0.0, gap)?
    };
    let (mut close, mut exact_range, mut min_gap) = (0usize, 0usize, f64::INFINITY);
    let mut grid = mrfluid::neighbour::NeighbourList::new(RADIUS)?;
    grid.rebuild(&pos, &vec![RADIUS; n], n, &sb);
    for &(i, j) in grid.pairs() {
        let g = sb.minimum_image(pos[i as usize] - pos[j as usize]).length() / RADIUS - 2.0;
        min_gap = min_gap.min(g);
        if g < 1.0 {
            close += 1;
        }
        if g <= 0.5 {
            exact_range += 1;
        }
    }
    let t = cpu_seconds();
    let w = Instant::now();
    let mut corrected = build(true)?;
    let (table_cpu, table_wall) = (cpu_seconds() - t, w.elapsed().as_secs_f64());
    let mut plain = build(false)?;
    println!(
        "N = {n} at phi = {phi}, B = {b_z} T, magnetic boundary {:?}, field method {} / {}",
        plain.magnetic_boundary(),
        plain.field_method_name(),
        corrected.field_method_name()
    );
    println!(
        "pairs with gap < 1 R: {close} ({:.2} per sphere), <= 0.5 R: {exact_range}; \
         smallest gap {min_gap:.3e} R (largest overlap {:.1e} R)",
        2.0 * close as f64 / n as f64,
        (-min_gap).max(0.0)
    );
    println!(
        "first corrected build (table + operator): cpu {table_cpu:.2} s, wall {table_wall:.2} s"
    );
    let (mut cp, mut cc, mut wp, mut wc) = (vec![], vec![], vec![], vec![]);
    let (mut ep, mut ec) = (0, 0);
    for _ in 0..rounds {
        for (sys, cpu, wall, evals) in [
            (&mut plain, &mut cp, &mut wp, &mut ep),
            (&mut corrected, &mut cc, &mut wc, &mut ec),
        ] {
            sys.reset_moments();
            let t = cpu_seconds();
            let w = Instant::now();
            let r = sys.solve_moments()?;
            cpu.push(cpu_seconds() - t);
            wall.push(w.elapsed().as_secs_f64());
            *evals = r.field_evaluations;
        }
    }
    let m_ratio = corrected.magnetization().z / plain.magnetization().z;
    let (mcp, mcc) = (median(&mut cp), median(&mut cc));
    let (mwp, mwc) = (median(&mut wp), median(&mut wc));
    println!("plain:     cpu {mcp:.3} s, wall {mwp:.3} s per solve ({ep} field evaluations)");
    println!("corrected: cpu {mcc:.3} s, wall {mwc:.3} s per solve ({ec} field evaluations)");
    println!(
        "overhead: cpu {:+.1} %, wall {:+.1} % (medians of {rounds}); M_corrected / M_plain = {m_ratio:.4}",
        100.0 * (mcc / mcp - 1.0),
        100.0 * (mwc / mwp - 1.0)
    );
    // the correction's own pass: cached pairs (as inside a solve) and with a pair-list
    // rebuild (positions changed, as in the first evaluation of a DEM step)
    let mut alone = NearContact::new(1.0)?.wrap(Box::new(Nothing), RADIUS, iron.chi_part(), sb)?;
    let moments = corrected.moments().to_vec();
    let (mut out, mut forces) = (vec![DVec3::ZERO; n], vec![DVec3::ZERO; n]);
    alone.fields(&pos, &moments, &mut out);
    let reps = 200;
    let t = cpu_seconds();
    for _ in 0..reps {
        alone.fields(&pos, &moments, &mut out);
    }
    let cached = (cpu_seconds() - t) / reps as f64;
    let t = cpu_seconds();
    for _ in 0..reps {
        alone.fields_and_forces(&pos, &moments, &mut out, &mut forces);
    }
    let cached_forces = (cpu_seconds() - t) / reps as f64;
    let mut shifted = pos.clone();
    let t = cpu_seconds();
    for k in 0..reps {
        shifted[0].x += 1e-12 * (k as f64 + 1.0);
        alone.fields(&shifted, &moments, &mut out);
    }
    let rebuilt = (cpu_seconds() - t) / reps as f64;
    println!(
        "correction pass alone ({} pairs): fields {:.2e} s, fields + forces {:.2e} s (cached \
         pairs), fields with the pair list rebuilt {:.2e} s; mean of {reps}; CPU",
        alone.corrected_pairs(),
        cached,
        cached_forces,
        rebuilt
    );
    Ok(())
}
