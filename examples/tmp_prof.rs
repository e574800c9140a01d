//! temporary profiling
use glam::DVec3;
use mrfluid::{FieldOperator, MagneticBoundary, PeriodicSum, Periodicity};
fn cpu() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap();
    let f: Vec<&str> = s.rsplit(')').next().unwrap().split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) / 100.0
}
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args[1].parse().unwrap();
    let b = if args[2] == "slab" {
        MagneticBoundary::Slab
    } else {
        MagneticBoundary::Poles
    };
    let reps: usize = args[3].parse().unwrap();
    let neigh: f64 = args.get(4).map_or(0.0, |a| a.parse().unwrap());
    let h = 20e-6;
    let r = 0.5e-6;
    let v = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let l = (n as f64 * v / (0.3 * h)).sqrt();
    let pos = mrfluid::scene::random_suspension(0.3, r, l, l, 0.0, h, 1).unwrap();
    let bx = mrfluid::SimBox::slab(l, l, 0.0, h).unwrap();
    let m: Vec<DVec3> = pos
        .iter()
        .enumerate()
        .map(|(i, _)| {
            DVec3::new(
                0.3e-13 * ((i as f64) * 0.7).cos(),
                0.3e-13 * ((i as f64) * 0.7).sin(),
                1e-13,
            )
        })
        .collect();
    let geo = Periodicity::for_box(&bx, b).unwrap().unwrap();
    let mut op = PeriodicSum::new(geo, 1e-5).unwrap();
    if neigh > 0.0 {
        let density = pos.len() as f64 / (l * l * h);
        op = op
            .with_cutoff((3.0 * neigh / (4.0 * std::f64::consts::PI * density)).cbrt())
            .unwrap();
    }
    op = op.with_pair_cache(4 << 30);
    let mut out = vec![DVec3::ZERO; pos.len()];
    let mut f = vec![DVec3::ZERO; pos.len()];
    let show = |what: &str, c0: f64, op: &PeriodicSum| {
        let s = op.last_times();
        eprintln!(
            "{what:8} cpu {:.3} s; wall split mesh {:.3} layer(+cache) {:.3} target {:.3}",
            cpu() - c0,
            s.reciprocal,
            s.layer_sums,
            s.per_target
        );
    };
    let c = cpu();
    op.fields(&pos, &m, &mut out);
    show("cold", c, &op);
    let c = cpu();
    op.fields_and_forces(&pos, &m, &mut out, &mut f);
    show("forces", c, &op);
    let mut pos2 = pos.clone();
    for rep in 0..2 {
        for p in pos2.iter_mut() {
            p.x += 1e-12 * (rep as f64 + 1.0);
        }
        let c = cpu();
        op.fields(&pos2, &m, &mut out);
        show("moved", c, &op);
    }
    for _ in 0..reps {
        let c = cpu();
        op.fields(&pos2, &m, &mut out);
        show("warm", c, &op);
    }
    let mut fmm = mrfluid::FastMultipole::new(1e-5).unwrap();
    fmm.fields(&pos2, &m, &mut out);
    for _ in 0..reps {
        let c = cpu();
        fmm.fields(&pos2, &m, &mut out);
        eprintln!("fmm warm cpu {:.3}", cpu() - c);
    }
    let p = op.parameters().unwrap();
    eprintln!(
        "{:?} p {} layer k {}",
        p.mesh, p.order, p.layer_wave_vectors
    );
}
