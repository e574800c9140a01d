//! The crate's fast multipole method against FMM3D (PyPI `fmm3dpy`) on the same particles,
//! one thread each, at equal measured field error (issue 13).
//!
//! ```text
//! cargo run --release --example fmm3d_compare -- write SCENE.bin 100000
//! cargo run --release --example fmm3d_compare -- measure SCENE.bin
//! OMP_NUM_THREADS=1 python benches/peers/fmm3d_dipole.py SCENE.bin
//! ```
//!
//! `write` places `N` non-overlapping spheres of radius 0.5 um at volume fraction 0.3 in a
//! cube (the crate's seeded random sequential addition, `scene::random_suspension`), gives
//! them moments of 7e-13 A m^2 (iron near saturation) tilted at random from the z axis
//! (direction z + 0.3 times a random vector, normalised), computes the reference fields
//! [T] with the direct sum (`DirectSum`, all threads: `f64`, about 1e-15 relative) and
//! writes one little-endian binary file: `N` as `u64`, then for each particle
//! position \[m\], moment [A m^2], reference field \[T\] (nine `f64`).
//!
//! `measure` reads the file and, for requested accuracies 1e-3 ... 1e-9, times one field
//! evaluation of `FastMultipole` (one thread) **from scratch** (a new operator: tree,
//! interaction lists and all preparation included; median of 3) and **inside a solve**
//! (the same operator called again at the same positions with new moments, as in every
//! iteration of a self-consistent solve; median of 5), as CPU time of this process
//! (`/proc/self/stat`, which other jobs on the machine do not inflate) and wall time; and
//! the errors against the reference: $e_2 = \|\Delta\mathbf B\|_2/\|\mathbf B\|_2$ over all
//! particles and $e_\max$ = the largest per-particle error over the RMS field.
//! The companion script does the same for FMM3D's `lfmm3d` (dipoles, gradients at the
//! sources), which has no reuse between calls: its "inside a solve" time is its time from
//! scratch.

use std::error::Error;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::time::Instant;

use mrfluid::glam::DVec3;
use mrfluid::rng::Rng;
use mrfluid::{DirectSum, FastMultipole, FieldOperator};

const RADIUS: f64 = 0.5e-6;

#[path = "support/cputime.rs"]
mod cputime;
use cputime::cpu_seconds;

fn write(path: &str, n: usize) -> Result<(), Box<dyn Error>> {
    let v = mrfluid::consts::sphere_volume(RADIUS);
    let side = (n as f64 * v / 0.3).cbrt();
    let pos = mrfluid::scene::random_suspension(0.3, RADIUS, side, side, 0.0, side, 11)?;
    let mut rng = Rng::new(12);
    let mom: Vec<DVec3> = pos
        .iter()
        .map(|_| {
            let t = DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) - 0.5;
            7e-13 * (DVec3::Z + 0.6 * t).normalize()
        })
        .collect();
    let mut b = vec![DVec3::ZERO; pos.len()];
    let t = Instant::now();
    DirectSum::new().with_threads(0).fields(&pos, &mom, &mut b);
    eprintln!(
        "{} particles in a {:.1} um cube, direct reference in {:.1} s",
        pos.len(),
        side * 1e6,
        t.elapsed().as_secs_f64()
    );
    let mut out = BufWriter::new(File::create(path)?);
    out.write_all(&(pos.len() as u64).to_le_bytes())?;
    for ((p, m), f) in pos.iter().zip(&mom).zip(&b) {
        for x in [p.to_array(), m.to_array(), f.to_array()].concat() {
            out.write_all(&x.to_le_bytes())?;
        }
    }
    Ok(())
}

type Scene = (Vec<DVec3>, Vec<DVec3>, Vec<DVec3>);

fn read(path: &str) -> Result<Scene, Box<dyn Error>> {
    let mut input = BufReader::new(File::open(path)?);
    let mut word = [0u8; 8];
    input.read_exact(&mut word)?;
    let n = u64::from_le_bytes(word) as usize;
    let mut vals = vec![0.0f64; 9 * n];
    for v in vals.iter_mut() {
        input.read_exact(&mut word)?;
        *v = f64::from_le_bytes(word);
    }
    let vec3 =
        |k: usize, c: usize| DVec3::new(vals[9 * k + c], vals[9 * k + c + 1], vals[9 * k + c + 2]);
    Ok((
        (0..n).map(|k| vec3(k, 0)).collect(),
        (0..n).map(|k| vec3(k, 3)).collect(),
        (0..n).map(|k| vec3(k, 6)).collect(),
    ))
}

/// (e_2, e_max) of `b` against `reference`.
fn errors(b: &[DVec3], reference: &[DVec3]) -> (f64, f64) {
    let (mut d2, mut r2, mut dmax) = (0.0, 0.0, 0.0f64);
    for (x, r) in b.iter().zip(reference) {
        let d = (*x - *r).length_squared();
        d2 += d;
        r2 += r.length_squared();
        dmax = dmax.max(d);
    }
    let rms = (r2 / b.len() as f64).sqrt();
    ((d2 / r2).sqrt(), dmax.sqrt() / rms)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn measure(path: &str) -> Result<(), Box<dyn Error>> {
    let (pos, mom, reference) = read(path)?;
    let n = pos.len();
    println!(
        "mrfluid FastMultipole, one thread, N = {n}: per particle, median CPU (wall) time of one field evaluation"
    );
    println!("| requested | from scratch | inside a solve | e_2 | e_max |");
    println!("|---|---|---|---|---|");
    let mut b = vec![DVec3::ZERO; n];
    for eps in [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9] {
        let (mut cold_cpu, mut cold_wall) = (Vec::new(), Vec::new());
        for _ in 0..3 {
            let (t, c) = (Instant::now(), cpu_seconds());
            let mut op = FastMultipole::new(eps)?;
            op.fields(&pos, &mom, &mut b);
            cold_cpu.push(cpu_seconds() - c);
            cold_wall.push(t.elapsed().as_secs_f64());
        }
        let (e2, emax) = errors(&b, &reference);
        let mut op = FastMultipole::new(eps)?;
        op.fields(&pos, &mom, &mut b);
        let (mut warm_cpu, mut warm_wall) = (Vec::new(), Vec::new());
        let mut scaled = mom.clone();
        for k in 0..5 {
            // new moments at the same positions, as in a solver iteration
            let s = 1.0 + 1e-3 * (k + 1) as f64;
            for (m, m0) in scaled.iter_mut().zip(&mom) {
                *m = s * *m0;
            }
            let (t, c) = (Instant::now(), cpu_seconds());
            op.fields(&pos, &scaled, &mut b);
            warm_cpu.push(cpu_seconds() - c);
            warm_wall.push(t.elapsed().as_secs_f64());
        }
        let us = |s: f64| 1e6 * s / n as f64;
        println!(
            "| {eps:.0e} | {:.2} us ({:.2}) | {:.2} us ({:.2}) | {e2:.2e} | {emax:.2e} |",
            us(median(cold_cpu)),
            us(median(cold_wall)),
            us(median(warm_cpu)),
            us(median(warm_wall)),
        );
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: fmm3d_compare write FILE N | measure FILE";
    match args.first().map(String::as_str) {
        Some("write") => {
            let path = args.get(1).ok_or(usage)?;
            let n = args.get(2).ok_or(usage)?.parse::<f64>()? as usize;
            write(path, n)
        }
        Some("measure") => measure(args.get(1).ok_or(usage)?),
        _ => Err(usage.into()),
    }
}
