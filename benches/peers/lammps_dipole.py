#!/usr/bin/env python3
"""Peer benchmark: LAMMPS pppm/dipole on a laterally periodic (slab) or fully
periodic suspension of point dipoles, for comparison with mrfluid's periodic sums.

Configuration file (text, SI):
    first line : lx ly z_lo z_hi                      (metres)
    then       : x y z mx my mz   one line per particle (metres, A m^2)

Modes
    lammps_dipole.py CONFIG [--acc 1e-3 1e-4 1e-5] [--geometry slab periodic]
                     [--cutoff 3e-6] [--timeout 600] [--reps 5] [--out PREFIX]
    lammps_dipole.py --generate N PHI THICKNESS SEED OUT
    lammps_dipole.py --compare FORCES_A FORCES_B
    lammps_dipole.py --check            (only the 2-particle convention check)

Units. LAMMPS's dipole interaction is E = qqr2e * (mu1.mu2/r^3 - 3 (mu1.r)(mu2.r)/r^5);
the magnetic point-dipole energy in SI is mu0/(4 pi) * (same bracket) with m in A m^2.
Default `--units lj` (reduced): length unit D = 1e-6 m (the diameter), moment unit
M0 = 1e-13 A m^2, qqr2e = 1, hence force unit F0 = mu0/(4 pi) M0^2/D^4 = 1e-9 N and
energy/torque unit F0*D = 1e-15 N m; positions are passed as x/D, moments as m/M0,
forces come back multiplied by F0 and torques by F0*D.
`--units si` is kept as an option: moments are passed as mu = m * sqrt(1e-7/qqr2e)
(qqr2e = 1/(4 pi eps0) = 8.9876e9 there), forces come out in N directly. The direct
pair sum is identical in both, but pppm/dipole's set-up did not finish in SI within
8 minutes at N = 1e4, acc 1e-3 (lj: about 2 minutes). Its g_ewald Newton solver takes a numerical derivative with an absolute step of
1e-6 in inverse length units, zero at g_ewald ~ 1e6 /m, and its convergence
tolerance is also absolute; the fallback estimate then feeds the grid search. Hence the
reduced default. Both conventions are
verified on two particles (against 3 mu0 m^2/(2 pi r^4)) before every run.

Accuracy. LAMMPS reads `kspace_style pppm/dipole ACC` as an absolute force
accuracy ACC times the force between two unit charges at unit distance: in
`units lj` that reference is exactly F0 = 1e-9 N here, so ACC means an
absolute RMS force error ACC * 1e-9 N (in `units si` the reference would be
2.3e-8 N, so there the script gives `kspace_modify force ACC*F0` instead;
`--acc-mode lammps` passes ACC unchanged). It is not a relative error of this
problem's forces: the errors reached are measured with --compare.

Outputs per accuracy: PREFIX_ACC.txt with, per particle in input order,
fx fy fz (N) tx ty tz (N m, torque m x B). LAMMPS exposes no per-atom dipolar
field for this pair style; the field component perpendicular to m follows from
the torque, B_perp = -(m x T)/|m|^2 (not written).
"""
import argparse
import json
import math
import os
import queue
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

RADIUS = 0.5e-6
MU0_4PI = 1e-7
M0 = 1e-13
D = 2 * RADIUS  # 1e-6 m
F0 = MU0_4PI * M0 ** 2 / D ** 4  # 1e-9 N


# --------------------------------------------------------------------------
# configuration files
# --------------------------------------------------------------------------
def read_config(path):
    with open(path) as f:
        lx, ly, zlo, zhi = map(float, f.readline().split())
        rows = [list(map(float, line.split())) for line in f if line.strip()]
    return (lx, ly, zlo, zhi), rows


def generate(n, phi, thickness, seed, out):
    """Random sequential addition of non-overlapping spheres, laterally periodic
    square cell, centres at least one radius from the walls z=0 and z=thickness."""
    rng = random.Random(seed)
    a = RADIUS
    vol = n * (4.0 / 3.0) * math.pi * a ** 3 / phi
    lx = math.sqrt(vol / thickness)
    ly = lx
    d2 = (2 * a) ** 2
    nc = max(1, int(lx / (2 * a)))
    ncz = max(1, int(thickness / (2 * a)))
    cx, cz = lx / nc, thickness / ncz
    cells = {}
    pos = []
    attempts = 0
    t0 = time.time()
    while len(pos) < n:
        attempts += 1
        if attempts > 200 * n:
            sys.exit(f"generate: gave up after {attempts} attempts at {len(pos)} particles "
                     f"(phi {phi} too dense for random sequential addition?)")
        x = rng.random() * lx
        y = rng.random() * ly
        z = a + rng.random() * (thickness - 2 * a)
        i, j, k = int(x / cx) % nc, int(y / cx) % nc, min(int(z / cz), ncz - 1)
        ok = True
        for di in (-1, 0, 1):
            ii = (i + di) % nc
            for dj in (-1, 0, 1):
                jj = (j + dj) % nc
                for dk in (-1, 0, 1):
                    kk = k + dk
                    if kk < 0 or kk >= ncz:
                        continue
                    for (px, py, pz) in cells.get((ii, jj, kk), ()):
                        dx = x - px
                        dx -= lx * round(dx / lx)
                        dy = y - py
                        dy -= ly * round(dy / ly)
                        dz = z - pz
                        if dx * dx + dy * dy + dz * dz < d2:
                            ok = False
                            break
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            cells.setdefault((i, j, k), []).append((x, y, z))
            pos.append((x, y, z))
    with open(out, "w") as f:
        f.write(f"{lx:.17g} {ly:.17g} 0 {thickness:.17g}\n")
        for (x, y, z) in pos:
            phi_t = rng.random() * 2 * math.pi
            mx, my, mz = 0.3 * M0 * math.cos(phi_t), 0.3 * M0 * math.sin(phi_t), M0
            f.write(f"{x:.17g} {y:.17g} {z:.17g} {mx:.17g} {my:.17g} {mz:.17g}\n")
    print(f"wrote {out}: N={n} phi={phi} thickness={thickness} lx=ly={lx:.6g} m "
          f"({attempts} attempts, {time.time() - t0:.1f} s)")


# --------------------------------------------------------------------------
# LAMMPS worker (runs in its own process so it can be killed)
# --------------------------------------------------------------------------
def worker(spec):
    import numpy as np
    from lammps import lammps

    cfg, acc, geom, cutoff = spec["config"], spec["acc"], spec["geometry"], spec["cutoff"]
    (lx, ly, zlo, zhi), rows = read_config(cfg)
    logfile = spec["log"]
    units = spec.get("units", "lj")
    lmp = lammps(cmdargs=["-log", logfile, "-screen", "none", "-nocite"])
    if units == "si":
        lmp.command("units si")
        qqr2e = lmp.extract_global("qqr2e")  # only set by the units command
        lu, mu_scale, fu, tu = 1.0, math.sqrt(MU0_4PI / qqr2e), 1.0, 1.0
    else:
        # reduced units: length D = 1e-6 m, moment M0 = 1e-13 A m^2, qqr2e = 1, so the
        # force unit is F0 = mu0/(4 pi) M0^2/D^4 = 1e-9 N and the energy/torque unit F0*D
        lmp.command("units lj")
        lu, mu_scale, fu, tu = 1.0 / D, 1.0 / M0, F0, F0 * D
    rc = cutoff * lu

    tmp = tempfile.NamedTemporaryFile("w", suffix=".data", delete=False)
    with tmp as f:
        f.write("mrfluid peer configuration\n\n")
        f.write(f"{len(rows)} atoms\n1 atom types\n\n")
        f.write(f"0 {lx * lu:.17g} xlo xhi\n0 {ly * lu:.17g} ylo yhi\n"
                f"{zlo * lu:.17g} {zhi * lu:.17g} zlo zhi\n\n")
        f.write("Atoms # hybrid\n\n")
        # hybrid sphere dipole: id type x y z diameter density q mux muy muz
        for i, (x, y, z, mx, my, mz) in enumerate(rows, 1):
            f.write(f"{i} 1 {x * lu:.17g} {y * lu:.17g} {z * lu:.17g} {2 * RADIUS * lu:.17g} 1 0 "
                    f"{mx * mu_scale:.17g} {my * mu_scale:.17g} {mz * mu_scale:.17g}\n")
    boundary = "p p f" if geom == "slab" else "p p p"
    cmds = [
        "atom_style hybrid sphere dipole",
        "atom_modify map array",
        f"boundary {boundary}",
        f"read_data {tmp.name}",
        # explicit skin (units si would default to 1 mm: everything a neighbour)
        f"neighbor {0.1 * rc:.17g} bin",
        "neigh_modify every 1 delay 0 check yes",
        # thermo output of energy/pressure would make LAMMPS compute energies and the
        # virial (6 more FFTs in pppm/dipole) on the printed steps: forces only
        "thermo_style custom step",
        # LJ part switched off (epsilon 0); the second cut-off is the Coulomb/dipole one
        f"pair_style lj/cut/dipole/long {rc:.17g} {rc:.17g}",
        f"pair_coeff * * 0.0 {2 * RADIUS * lu:.17g}",
    ]
    if spec.get("kspace", "pppm") == "pppm":
        cmds.append(f"kspace_style pppm/dipole {acc:.6g}")
        if spec.get("acc_mode", "f0") == "f0" and units == "si":
            # in units lj LAMMPS's reference force (two unit charges at unit distance)
            # already is F0; in si it is 2.3e-8 N, so give the absolute force instead
            cmds.append(f"kspace_modify force {acc * F0:.6g}")
        if geom == "slab":
            cmds.append("kspace_modify slab 3.0")
        if spec.get("gewald"):  # fixed Ewald parameter and mesh (skips LAMMPS's grid search)
            cmds.append(f"kspace_modify gewald {spec['gewald'] / lu:.17g} mesh {spec['mesh']}")
    else:  # direct, cut-off pair sum only (for the convention check)
        cmds[-2] = f"pair_style lj/cut/dipole/cut {rc:.17g} {rc:.17g}"
    for c in cmds:
        lmp.command(c)
    os.unlink(tmp.name)

    t0 = time.perf_counter()
    lmp.command("run 0")
    t_setup = time.perf_counter() - t0
    print(f"SETUP {t_setup}", flush=True)

    # wall and CPU time of this (one-thread) process per evaluation: the CPU time stays
    # meaningful on a machine loaded by other jobs
    times, cpus = [], []
    for _ in range(spec.get("reps", 5)):
        t0, c0 = time.perf_counter(), time.process_time()
        lmp.command("run 1 pre no post no")  # no integrator fix: atoms stay put
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)

    # After a move: every atom displaced by 1e-6 length units (1e-12 m in units lj), and a
    # neighbour rebuild forced on every step, as a DEM step pays it (the default `check
    # yes` would skip the rebuild for so small a move). Only the `run 1` is timed.
    moved, moved_cpus = [], []
    if spec.get("moved_reps", 0) > 0:
        lmp.command("neigh_modify every 1 delay 0 check no")
        for rep in range(spec["moved_reps"]):
            lmp.command(f"displace_atoms all move {1e-12 * lu * (rep + 1):.6g} 0 0 units box")
            t0, c0 = time.perf_counter(), time.process_time()
            lmp.command("run 1 pre no post no")
            moved.append(time.perf_counter() - t0)
            moved_cpus.append(time.process_time() - c0)

    n = lmp.get_natoms()
    ids = np.array(lmp.numpy.extract_atom("id")[:n])
    order = np.argsort(ids)
    f = np.array(lmp.numpy.extract_atom("f")[:n])[order] * fu
    t = np.array(lmp.numpy.extract_atom("torque")[:n])[order] * tu
    res = {"units": units, "setup": t_setup, "eval": statistics.median(times), "evals": times, "n": n,
           "eval_moved": statistics.median(moved) if moved else None, "evals_moved": moved,
           "cpu": statistics.median(cpus), "cpu_moved": statistics.median(moved_cpus) if moved else None}
    if spec.get("out"):
        header = (f"# LAMMPS pppm/dipole {geom} acc={acc:g} ({spec.get('acc_mode', 'f0')}, units {units}) "
                  f"cutoff={cutoff:g} m; columns fx fy fz [N] tx ty tz [N m]")
        np.savetxt(spec["out"], np.hstack([f, t]), fmt="%.10e", header=header, comments="")
    else:
        res["forces"] = f.tolist()
    lmp.close()
    print("RESULT " + json.dumps(res), flush=True)


def worker_env():
    env = dict(os.environ)
    link = os.path.join(sys.prefix, "lib", "mpilink")
    if os.path.isdir(link):
        env["LD_LIBRARY_PATH"] = link + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env["OMP_NUM_THREADS"] = "1"
    return env


def run_worker(spec, timeout):
    """Returns (result dict | None, status string)."""
    p = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", json.dumps(spec)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=worker_env(), start_new_session=True)
    q = queue.Queue()

    def reader():
        for line in p.stdout:
            q.put(line)
        q.put(None)

    threading.Thread(target=reader, daemon=True).start()
    deadline = time.time() + timeout
    setup_done = False
    while True:
        try:
            line = q.get(timeout=max(0.0, deadline - time.time()))
        except queue.Empty:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            return None, ("gave up: set-up > %g s" % timeout) if not setup_done \
                else ("gave up: evaluations > %g s" % timeout)
        if line is None:
            p.wait()
            err = p.stderr.read().strip().splitlines()
            return None, "failed: " + (err[-1] if err else f"exit {p.returncode}")
        if line.startswith("SETUP"):
            setup_done = True
            deadline = time.time() + timeout  # evaluations get their own budget
        elif line.startswith("RESULT"):
            p.wait()
            return json.loads(line[7:]), "ok"


def parse_log(path):
    info = {}
    try:
        with open(path) as f:
            for line in f:
                s = line.strip()
                if s.startswith("G vector"):
                    info["g_ewald"] = s.split("=")[1].strip()
                elif s.startswith("grid ="):
                    info["grid"] = s.split("=")[1].strip()
                elif "estimated absolute RMS force accuracy" in s:
                    info["est_abs"] = s.split("=")[1].strip()
                elif "estimated relative force accuracy" in s:
                    info["est_rel"] = s.split("=")[1].strip()
    except OSError:
        pass
    return info


# --------------------------------------------------------------------------
# 2-particle convention check
# --------------------------------------------------------------------------
def check(timeout, workdir, units):
    r = 2e-6
    box = 40e-6
    cfg = os.path.join(workdir, "pair_check.cfg")
    with open(cfg, "w") as f:
        f.write(f"{box} {box} 0 {box}\n")
        c = box / 2
        f.write(f"{c} {c} {c - r / 2} 0 0 {M0}\n{c} {c} {c + r / 2} 0 0 {M0}\n")
    exact = 3 * (4 * math.pi * 1e-7) * M0 ** 2 / (2 * math.pi * r ** 4)
    print(f"2-particle check: two m = {M0:g} A m^2 along z, {r:g} m apart along z; "
          f"3 mu0 m^2/(2 pi r^4) = {exact:.6e} N (attractive)")
    ok = True
    # PPPM with a fixed g_ewald (alpha r_c = 3.5) and mesh: LAMMPS's own grid search
    # takes minutes for two particles in a large box (its error estimate scales with
    # 1/sqrt(N)), see the module docstring.
    for kspace, geom, acc, u in (("cut", "periodic", 0, "si"), ("cut", "periodic", 0, "lj"),
                                 ("pppm", "periodic", 1e-6, units), ("pppm", "slab", 1e-6, units)):
        spec = {"config": cfg, "acc": acc, "geometry": geom, "cutoff": 5e-6, "reps": 1,
                "kspace": kspace, "units": u, "gewald": 3.5 / 5e-6,
                "mesh": "64 64 64" if geom == "periodic" else "64 64 192",
                "log": os.path.join(workdir, f"pair_check_{kspace}_{geom}_{u}.log")}
        res, status = run_worker(spec, timeout)
        if res is None:
            print(f"  {kspace:4s} {geom:8s}: {status}")
            ok = False
            continue
        f = res["forces"]
        fz0, fz1 = f[0][2], f[1][2]
        rel = abs(fz0 - exact) / exact
        label = (f"units {u}: " + ("lj/cut/dipole/cut" if kspace == "cut" else
                 f"pppm/dipole {geom} (alpha r_c 3.5)"))
        print(f"  {label:42s}: F_z(lower) = {fz0:+.6e} N, F_z(upper) = {fz1:+.6e} N, "
              f"rel. dev. {rel:.2e}")
        tol = 1e-9 if kspace == "cut" else 2e-3  # pppm: periodic images of a 40 um box
        if not (rel < tol and fz0 > 0 and abs(fz0 + fz1) < tol * exact):
            ok = False
    print("  convention check:", "PASSED" if ok else "FAILED")
    return ok


# --------------------------------------------------------------------------
def compare(a, b):
    import numpy as np
    fa = np.loadtxt(a, comments="#", ndmin=2)[:, :3]
    fb = np.loadtxt(b, comments="#", ndmin=2)[:, :3]
    if fa.shape != fb.shape:
        sys.exit(f"shape mismatch {fa.shape} vs {fb.shape}")
    d = np.linalg.norm(fa - fb, axis=1)
    e2 = math.sqrt((d ** 2).sum() / (np.linalg.norm(fb, axis=1) ** 2).sum())
    rms = math.sqrt((np.linalg.norm(fb, axis=1) ** 2).mean())
    print(f"N={len(fa)}  e2 = {e2:.3e}  max|Fa-Fb|/rms|Fb| = {d.max() / rms:.3e}  "
          f"(rms|Fb| = {rms:.4e} N)")
    return e2, d.max() / rms


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--generate", nargs=5, metavar=("N", "PHI", "THICKNESS", "SEED", "OUT"))
    ap.add_argument("--compare", nargs=2, metavar=("FORCES_A", "FORCES_B"))
    ap.add_argument("--check", action="store_true", help="only the 2-particle check")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--acc", nargs="+", type=float, default=[1e-3, 1e-4, 1e-5])
    ap.add_argument("--acc-mode", choices=["f0", "lammps"], default="f0",
                    help="f0: absolute accuracy ACC*1e-9 N (default); lammps: ACC as LAMMPS reads it")
    ap.add_argument("--geometry", nargs="+", choices=["slab", "periodic"], default=["slab", "periodic"])
    ap.add_argument("--cutoff", type=float, default=3e-6, help="real-space cut-off, m")
    ap.add_argument("--timeout", type=float, default=600.0, help="s, per accuracy set-up")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--moved-reps", type=int, default=0,
                    help="evaluations after moving the atoms (forced neighbour rebuild), timed apart")
    ap.add_argument("--out", help="output prefix (default CONFIG without extension + _GEOMETRY)")
    ap.add_argument("--skip-check", action="store_true")
    ap.add_argument("--units", choices=["lj", "si"], default="lj",
                    help="LAMMPS unit system (default lj: D = 1e-6 m, M0 = 1e-13 A m^2, F0 = 1e-9 N)")
    args = ap.parse_args()

    if args.worker:
        worker(json.loads(args.worker))
        return
    if args.generate:
        n, phi, th, seed, out = args.generate
        generate(int(float(n)), float(phi), float(th), int(seed), out)
        return
    if args.compare:
        compare(*args.compare)
        return
    workdir = os.path.dirname(os.path.abspath(args.config)) if args.config else tempfile.mkdtemp()
    if args.check or not args.skip_check:
        if not check(args.timeout, workdir, args.units):
            sys.exit("2-particle convention check failed; not running the big case")
        if args.check:
            return
    if not args.config:
        ap.error("CONFIG required")

    _, rows = read_config(args.config)
    base = os.path.splitext(args.config)[0]
    print(f"\n{args.config}: N = {len(rows)}, cut-off {args.cutoff:g} m, "
          f"units {args.units}, accuracy mode {args.acc_mode}, {args.reps} evaluations after set-up")
    table = []
    for geom in args.geometry:
        prefix = (args.out or base) + "_" + geom
        for acc in args.acc:
            out = f"{prefix}_{acc:.0e}.txt"
            spec = {"config": args.config, "acc": acc, "geometry": geom, "cutoff": args.cutoff,
                    "reps": args.reps, "moved_reps": args.moved_reps, "acc_mode": args.acc_mode, "out": out, "units": args.units,
                    "log": f"{prefix}_{acc:.0e}.log"}
            t0 = time.time()
            res, status = run_worker(spec, args.timeout)
            info = parse_log(spec["log"])
            row = (geom, acc, res, status, info, out, time.time() - t0)
            table.append(row)
            print(f"  {geom} acc {acc:g}: {status}" + (f", set-up {res['setup']:.2f} s, "
                  f"eval {res['eval']:.3f} s wall {res['cpu']:.3f} s cpu, after a move "
                  f"{res['eval_moved'] if res.get('eval_moved') is not None else float('nan'):.3f} s wall "
                  f"{res['cpu_moved'] if res.get('cpu_moved') is not None else float('nan'):.3f} s cpu, grid {info.get('grid')}, g_ewald {info.get('g_ewald')}"
                  if res else ""), flush=True)
    print("\n| geometry | acc | set-up (first run 0) | per evaluation (median) | PPPM grid | "
          "g_ewald (LAMMPS length units^-1) | LAMMPS est. abs. force acc. (LAMMPS force units) | status |")
    print("|---|---|---|---|---|---|---|---|")
    for geom, acc, res, status, info, out, _ in table:
        if res:
            print(f"| {geom} | {acc:g} | {res['setup']:.2f} s | {res['eval']:.3f} s | "
                  f"{info.get('grid', '?')} | {info.get('g_ewald', '?')} | "
                  f"{info.get('est_abs', '?')} | ok |")
        else:
            print(f"| {geom} | {acc:g} | - | - | {info.get('grid', '?')} | "
                  f"{info.get('g_ewald', '?')} | - | {status} |")


if __name__ == "__main__":
    main()
