//! Observers of long work (issue 14, item 7): progress counts, clean stops, the state a stop
//! leaves behind, break values passed through, and the functions without an observer
//! unchanged bit for bit.
//!
//! Every comparison here is exact (`to_bits`): an observer must not change any arithmetic,
//! and a stopped sweep must be the same computation as a shorter sweep.

use std::io::{self, Write};
use std::ops::ControlFlow;

use mrfluid::glam::DVec3;
use mrfluid::progress::{Outcome, Progress};
use mrfluid::scene::{random_suspension, random_suspension_until, Suspension};
use mrfluid::{CurveRow, MagnetizationRow, Material, SimBox, System, Tanh, MU0};

const R: f64 = 0.5e-6;
const FIELDS: [f64; 6] = [0.0, 0.05, 0.1, 0.2, 0.4, 0.8];

/// FNV-1a over the bit patterns: a fingerprint that changes with any bit of any value.
fn fnv(values: impl IntoIterator<Item = f64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        for byte in v.to_bits().to_le_bytes() {
            h ^= byte as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn xyz(p: &[DVec3]) -> impl Iterator<Item = f64> + '_ {
    p.iter().flat_map(|q| [q.x, q.y, q.z])
}

fn curve_bits(rows: &[CurveRow]) -> Vec<u64> {
    rows.iter()
        .flat_map(|r| {
            [
                r.b_applied,
                r.magnetization,
                r.scaled_magnetization,
                r.mu_r_dif,
                r.field_evaluations as f64,
                r.residual,
            ]
        })
        .map(f64::to_bits)
        .collect()
}

fn sweep_bits(rows: &[MagnetizationRow]) -> Vec<u64> {
    rows.iter()
        .flat_map(|r| {
            [
                r.b_applied,
                r.magnetization,
                r.scaled_magnetization,
                r.field_evaluations as f64,
                r.residual,
            ]
        })
        .map(f64::to_bits)
        .collect()
}

fn bits(p: &[DVec3]) -> Vec<u64> {
    xyz(p).map(f64::to_bits).collect()
}

/// 83 non-overlapping iron spheres at phi = 0.2 in an open 6 um cube: dense enough that the
/// moment solves and the GMRES tangent solves take several iterations each.
fn suspension() -> Vec<DVec3> {
    random_suspension(0.2, R, 6e-6, 6e-6, 0.0, 6e-6, 11).unwrap()
}

fn system(positions: &[DVec3]) -> System {
    let iron = Material::new(Tanh::new(1.709 / MU0, 5.7).unwrap(), -1.0 / 3.0).unwrap();
    System::builder()
        .magnetic_particles(positions, R, iron)
        .fluid_volume(216e-18)
        .build()
        .unwrap()
}

#[test]
fn sweep_observers_count_every_field_to_the_total() {
    let p = suspension();
    let n = FIELDS.len() as u64;
    let mut seen: Vec<(Progress, MagnetizationRow)> = Vec::new();
    let out = system(&p)
        .magnetization_sweep_until(DVec3::Z, &FIELDS, |pr, row| {
            seen.push((*pr, *row));
            ControlFlow::<()>::Continue(())
        })
        .unwrap();
    let rows = out.finished().expect("the observer never stops");
    let dones: Vec<u64> = seen.iter().map(|(p, _)| p.done).collect();
    assert_eq!(dones, (1..=n).collect::<Vec<_>>());
    assert!(seen.iter().all(|(p, _)| p.total == Some(n)
        && p.what == "magnetization sweep"
        && p.residual.is_none()));
    // the observer is handed each row as it is returned
    let handed: Vec<MagnetizationRow> = seen.iter().map(|(_, r)| *r).collect();
    assert_eq!(sweep_bits(&handed), sweep_bits(&rows));
    assert_eq!(seen.last().unwrap().0.fraction(), Some(1.0));

    let mut dones = Vec::new();
    let out = system(&p)
        .magnetization_curve_until(DVec3::Z, &FIELDS, |pr, row| {
            assert_eq!(pr.what, "magnetization curve");
            dones.push((pr.done, pr.total, row.b_applied));
            ControlFlow::<()>::Continue(())
        })
        .unwrap();
    assert!(out.is_finished());
    let expected: Vec<_> = FIELDS
        .iter()
        .enumerate()
        .map(|(k, b)| (k as u64 + 1, Some(n), *b))
        .collect();
    assert_eq!(dones, expected);
}

/// Stopping after k rows returns those k rows and leaves the system exactly as a sweep of
/// the first k fields does: applied field the k-th, moments bit for bit equal.
#[test]
fn a_stopped_sweep_keeps_its_rows_and_the_last_finished_field() {
    let p = suspension();
    let full = system(&p).magnetization_curve(DVec3::Z, &FIELDS).unwrap();
    for k in [1usize, 3, 6] {
        let mut sys = system(&p);
        let out = sys
            .magnetization_curve_until(DVec3::Z, &FIELDS, |pr, _| {
                if pr.done == k as u64 {
                    ControlFlow::Break(pr.done * 10)
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        let Outcome::Stopped { partial, value } = out else {
            panic!("the observer stopped after {k} rows");
        };
        assert_eq!(value, k as u64 * 10);
        assert_eq!(partial.len(), k);
        assert_eq!(curve_bits(&partial), curve_bits(&full[..k]));
        assert_eq!(sys.applied_field(), DVec3::Z * FIELDS[k - 1]);
        assert!(sys.is_solved());
        let mut fresh = system(&p);
        fresh.magnetization_curve(DVec3::Z, &FIELDS[..k]).unwrap();
        assert_eq!(bits(sys.moments()), bits(fresh.moments()));

        // the same for the sweep without mu_r,dif
        let mut sys = system(&p);
        let out = sys
            .magnetization_sweep_until(DVec3::Z, &FIELDS, |pr, _| {
                if pr.done == k as u64 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        let Outcome::Stopped { partial, .. } = out else {
            panic!("the observer stopped after {k} rows");
        };
        let mut fresh = system(&p);
        let shorter = fresh.magnetization_sweep(DVec3::Z, &FIELDS[..k]).unwrap();
        assert_eq!(sweep_bits(&partial), sweep_bits(&shorter));
        assert_eq!(sys.applied_field(), DVec3::Z * FIELDS[k - 1]);
        assert_eq!(bits(sys.moments()), bits(fresh.moments()));
    }
}

/// A writer that accepts `lines` lines, then fails as a full disk does.
struct FullAfter {
    lines: usize,
    written: Vec<u8>,
}

impl Write for FullAfter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.lines == 0 {
            return Err(io::Error::new(
                io::ErrorKind::StorageFull,
                "disk full (test)",
            ));
        }
        self.lines -= buf.iter().filter(|&&c| c == b'\n').count().min(self.lines);
        self.written.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// An observer that writes every row and breaks with the write's error: the caller gets
/// that very error (kind and message), the rows written are the rows returned.
#[test]
fn an_observer_error_is_passed_through_unchanged() {
    let p = suspension();
    let mut out_file = FullAfter {
        lines: 3,
        written: Vec::new(),
    };
    let mut sys = system(&p);
    let out = sys
        .magnetization_sweep_until(DVec3::Z, &FIELDS, |_, row| {
            match writeln!(out_file, "{:6.4} {:+.9e}", row.b_applied, row.magnetization) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => ControlFlow::Break(e),
            }
        })
        .unwrap();
    let Outcome::Stopped { partial, value } = out else {
        panic!("the fourth line does not fit");
    };
    assert_eq!(value.kind(), io::ErrorKind::StorageFull);
    assert_eq!(value.to_string(), "disk full (test)");
    assert_eq!(partial.len(), 4, "the row whose line failed is finished");
    let text = String::from_utf8(out_file.written).unwrap();
    assert_eq!(text.lines().count(), 3);
    for (line, row) in text.lines().zip(&partial) {
        let m: f64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
        // the line holds 10 significant digits of the row's magnetization
        assert!((m - row.magnetization).abs() <= 1e-9 * row.magnetization.abs());
    }
    // into_result hands the error to `?`
    let err = system(&p)
        .differential_permeability_until(|_| {
            ControlFlow::Break(io::Error::new(io::ErrorKind::Interrupted, "user pressed q"))
        })
        .unwrap()
        .into_result()
        .unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::Interrupted);
}

// Printed by the calls of the test below on commit 49a9f06 (before the observers).
const FP_SUSPENSION: u64 = 0xf662_f029_245a_3ed1;
const FP_SUSPENSION_40: u64 = 0xf589_3f5e_06ce_149c;
const FP_GAP: u64 = 0xb385_9003_c9a0_3367;
const FP_CURVE: u64 = 0x918a_cb9f_356c_8074;
const FP_CURVE_MOMENTS: u64 = 0xe1cf_d36f_cd56_9193;
const FP_SWEEP: u64 = 0x21bd_691d_085b_abc2;
const MU_BITS: u64 = 0x3ff6_03f9_6b2b_7624;
const CHI_BITS: u64 = 0x3fd9_2c99_ab28_0c9c;

/// The functions without an observer are thin wrappers: these fingerprints were printed by
/// the same calls on the code before the observers existed (commit 49a9f06), so any change
/// of any bit of a row, a moment or a position fails here. The placements' fingerprints
/// hold on every CPU; the magnetic ones were printed on an AVX-512 CPU and hold where the
/// direct sums run the same (AVX-512) kernel: elsewhere the kernel's rounding differs (to
/// about 1e-15), so there the wrappers are compared bit for bit with their `_until`
/// variants instead (also done on AVX-512 CPUs).
#[test]
fn wrappers_equal_the_functions_before_observers_bit_for_bit() {
    let p = suspension();
    assert_eq!(p.len(), 83);
    assert_eq!(fnv(xyz(&p)), FP_SUSPENSION);
    let p40 = random_suspension(0.4, R, 6e-6, 6e-6, 0.0, 6e-6, 5).unwrap();
    assert_eq!(fnv(xyz(&p40)), FP_SUSPENSION_40);
    let sim_box = SimBox::slab(8e-6, 8e-6, 0.0, 6e-6).unwrap();
    let gap = Suspension::new(0.2, R)
        .with_seed(3)
        .in_gap(&sim_box, R)
        .unwrap();
    assert_eq!(fnv(xyz(&gap)), FP_GAP);

    let same_kernel = mrfluid::field::Kernel::best() == mrfluid::field::Kernel::Avx512;
    let mut sys = system(&p);
    let rows = sys.magnetization_curve(DVec3::Z, &FIELDS).unwrap();
    let mut twin = system(&p);
    let rows_until = twin
        .magnetization_curve_until(DVec3::Z, &FIELDS, |_, _| ControlFlow::<()>::Continue(()))
        .unwrap()
        .finished()
        .unwrap();
    let row_values = |r: &CurveRow| {
        [
            r.b_applied,
            r.magnetization,
            r.scaled_magnetization,
            r.mu_r_dif,
            r.field_evaluations as f64,
            r.residual,
        ]
    };
    assert_eq!(
        fnv(rows.iter().flat_map(row_values)),
        fnv(rows_until.iter().flat_map(row_values))
    );
    assert_eq!(bits(sys.moments()), bits(twin.moments()));
    if same_kernel {
        assert_eq!(fnv(rows.iter().flat_map(row_values)), FP_CURVE);
        assert_eq!(fnv(xyz(sys.moments())), FP_CURVE_MOMENTS);
    }
    let rows = system(&p).magnetization_sweep(DVec3::Z, &FIELDS).unwrap();
    let rows_until = system(&p)
        .magnetization_sweep_until(DVec3::Z, &FIELDS, |_, _| ControlFlow::<()>::Continue(()))
        .unwrap()
        .finished()
        .unwrap();
    let row_values = |r: &MagnetizationRow| {
        [
            r.b_applied,
            r.magnetization,
            r.scaled_magnetization,
            r.field_evaluations as f64,
            r.residual,
        ]
    };
    assert_eq!(
        fnv(rows.iter().flat_map(row_values)),
        fnv(rows_until.iter().flat_map(row_values))
    );
    let mut sys = system(&p);
    sys.set_applied_field(DVec3::new(0.0, 0.0, 0.3)).unwrap();
    let mu = sys.differential_permeability().unwrap();
    let chi = sys.low_field_susceptibility().unwrap();
    let mut twin = system(&p);
    twin.set_applied_field(DVec3::new(0.0, 0.0, 0.3)).unwrap();
    let go = |_: &Progress| ControlFlow::<()>::Continue(());
    let mu_until = twin
        .differential_permeability_until(go)
        .unwrap()
        .finished()
        .unwrap();
    let chi_until = twin
        .low_field_susceptibility_until(go)
        .unwrap()
        .finished()
        .unwrap();
    assert_eq!(mu.to_bits(), mu_until.to_bits());
    assert_eq!(chi.to_bits(), chi_until.to_bits());
    if same_kernel {
        assert_eq!(fnv(rows.iter().flat_map(row_values)), FP_SWEEP);
        assert_eq!(mu.to_bits(), MU_BITS);
        assert_eq!(chi.to_bits(), CHI_BITS);
    }

    // and the `_until` variants with an observer that never stops give the same
    let out = random_suspension_until(0.4, R, 6e-6, 6e-6, 0.0, 6e-6, 5, |_| {
        ControlFlow::<()>::Continue(())
    })
    .unwrap();
    assert_eq!(bits(&out.finished().unwrap()), bits(&p40));
    let out = Suspension::new(0.2, R)
        .with_seed(3)
        .in_gap_until(&sim_box, R, |_| ControlFlow::<()>::Continue(()))
        .unwrap();
    assert_eq!(bits(&out.finished().unwrap()), bits(&gap));
}

/// A sweep written out by hand (set the field, solve, query) gives the curve's rows: the
/// curve's warm starts and tangent solves are the public calls'.
#[test]
fn the_curve_equals_a_hand_written_sweep() {
    let p = suspension();
    let rows = system(&p).magnetization_curve(DVec3::Z, &FIELDS).unwrap();
    let mut sys = system(&p);
    for (b, row) in FIELDS.iter().zip(&rows) {
        sys.set_applied_field(DVec3::Z * *b).unwrap();
        let report = sys.solve_moments().unwrap();
        let mut products = 0;
        let mu = sys
            .differential_permeability_until(|pr| {
                products = pr.done;
                ControlFlow::<()>::Continue(())
            })
            .unwrap()
            .finished()
            .unwrap();
        assert_eq!(mu.to_bits(), row.mu_r_dif.to_bits(), "B = {b} T");
        assert_eq!(sys.magnetization().z.to_bits(), row.magnetization.to_bits());
        // the row counts the moment solve's and the tangent solve's field evaluations;
        // the observer's last `done` is the tangent solve's count
        assert_eq!(
            report.field_evaluations + products as usize,
            row.field_evaluations
        );
    }
}

/// The tangent solve reports every GMRES product (done = 1, 2, ...) with a residual that
/// ends below the tolerance 1e-11; a stop part-way changes nothing of the system.
#[test]
fn stopping_the_tangent_solve_changes_nothing() {
    let p = suspension();
    let mut sys = system(&p);
    sys.set_applied_field(DVec3::new(0.0, 0.0, 0.3)).unwrap();
    sys.solve_moments().unwrap();
    let mut seen = Vec::new();
    let mu = sys
        .differential_permeability_until(|pr| {
            seen.push(*pr);
            ControlFlow::<()>::Continue(())
        })
        .unwrap()
        .finished()
        .unwrap();
    assert!(seen.len() > 3, "a dense suspension needs several products");
    for (k, pr) in seen.iter().enumerate() {
        assert_eq!(pr.done, k as u64 + 1);
        assert_eq!(pr.total, None);
        assert_eq!(pr.what, "tangent solve (GMRES)");
    }
    let last = seen.last().unwrap().residual.unwrap();
    assert!(last <= 1e-11, "final relative residual {last:e}");
    assert!(seen[0].residual.unwrap() > last);

    let moments = bits(sys.moments());
    let local: Vec<DVec3> = (0..sys.n_magnetic()).map(|i| sys.local_field(i)).collect();
    let report = sys.last_report().cloned();
    let field = sys.applied_field();
    for k in [1u64, 3, seen.len() as u64] {
        let out = sys
            .differential_permeability_until(|pr| {
                if pr.done == k {
                    ControlFlow::Break(pr.residual)
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap();
        assert_eq!(
            out,
            Outcome::Stopped {
                partial: (),
                value: seen[k as usize - 1].residual
            }
        );
        assert_eq!(bits(sys.moments()), moments);
        let after: Vec<DVec3> = (0..sys.n_magnetic()).map(|i| sys.local_field(i)).collect();
        assert_eq!(bits(&after), bits(&local));
        assert_eq!(sys.last_report().cloned(), report);
        assert_eq!(sys.applied_field(), field);
        assert!(sys.is_solved());
    }
    // and the next full solve is unaffected by the stopped ones
    assert_eq!(
        sys.differential_permeability().unwrap().to_bits(),
        mu.to_bits()
    );
}

/// The zero-field tangent solve behind chi_MRF (Eq. 29): products counted from 1, the
/// same value bit for bit as without an observer, and a stop that returns its value.
#[test]
fn the_low_field_susceptibility_reports_and_stops() {
    let sys = system(&suspension());
    let mut done = Vec::new();
    let chi = sys
        .low_field_susceptibility_until(|pr| {
            done.push(pr.done);
            ControlFlow::<()>::Continue(())
        })
        .unwrap()
        .finished()
        .unwrap();
    assert!(done.len() > 3);
    assert!(done.iter().enumerate().all(|(k, d)| *d == k as u64 + 1));
    assert_eq!(
        chi.to_bits(),
        sys.low_field_susceptibility().unwrap().to_bits()
    );
    let out = sys
        .low_field_susceptibility_until(|pr| {
            if pr.done == 2 {
                ControlFlow::Break("stop")
            } else {
                ControlFlow::Continue(())
            }
        })
        .unwrap();
    assert_eq!(
        out,
        Outcome::Stopped {
            partial: (),
            value: "stop"
        }
    );
}

/// Placement: spheres placed 1..=N of N, then relaxation sweeps 1, 2, ... whose overlap
/// count ends at 0; a stop returns no positions and its value.
#[test]
fn placement_reports_spheres_then_sweeps_and_stops() {
    // phi = 0.4 needs a relaxation of several sweeps after the random sequential addition
    let mut placing = Vec::new();
    let mut relaxing = Vec::new();
    let out = random_suspension_until(0.4, R, 6e-6, 6e-6, 0.0, 6e-6, 5, |pr| {
        match pr.what {
            "placing spheres" => placing.push((pr.done, pr.total)),
            "removing overlaps" => relaxing.push((pr.done, pr.total, pr.residual)),
            other => panic!("unexpected stage {other}"),
        }
        ControlFlow::<()>::Continue(())
    })
    .unwrap();
    let n = out.finished().unwrap().len() as u64;
    let expected: Vec<_> = (1..=n).map(|k| (k, Some(n))).collect();
    assert_eq!(placing, expected);
    assert!(relaxing.len() > 1, "phi = 0.4 has overlaps to remove");
    for (k, r) in relaxing.iter().enumerate() {
        assert_eq!((r.0, r.1), (k as u64 + 1, None));
    }
    assert_eq!(relaxing.last().unwrap().2, Some(0.0));
    assert!(relaxing[0].2.unwrap() > 0.0);

    let out = random_suspension_until(0.4, R, 6e-6, 6e-6, 0.0, 6e-6, 5, |pr| {
        if pr.what == "removing overlaps" && pr.done == 1 {
            ControlFlow::Break("stop")
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap();
    assert_eq!(
        out,
        Outcome::Stopped {
            partial: (),
            value: "stop"
        }
    );
}
