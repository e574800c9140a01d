#!/usr/bin/env python3
"""FMM3D (PyPI `fmm3dpy`) on the scene written by `examples/fmm3d_compare.rs`.

    cargo run --release --example fmm3d_compare -- write /tmp/n1e5.bin 100000
    OMP_NUM_THREADS=1 python benches/peers/fmm3d_dipole.py /tmp/n1e5.bin

Install: `python -m venv venv && venv/bin/pip install fmm3dpy numpy`.

For each requested precision `eps`, `lfmm3d` evaluates the gradient of the Laplace
potential of the dipoles at the sources (`pg=2`, self term dropped). Its kernel is
1/(4 pi r), so the magnetic field is B = c * grad with c = +-mu0 (the sign depends on the
package's convention for the dipole term); c is fitted by least squares against the
reference and the script stops unless |c| equals mu0 to 1e-6, so a unit mistake cannot
pass silently. Errors as in the Rust example: e_2 = ||dB||_2 / ||B||_2 over all
particles, e_max = the largest per-particle error over the RMS field. Times: median of 3
calls, CPU time of this process (`time.process_time`, robust against other jobs when
OMP_NUM_THREADS=1) and wall time, per particle. FMM3D keeps nothing between calls, so its
time inside a self-consistent solve equals its time from scratch.
"""

import os
import sys
import time

if os.environ.get("OMP_NUM_THREADS") != "1":
    sys.exit("set OMP_NUM_THREADS=1 (one thread, as the Rust side)")

import numpy as np  # noqa: E402
import fmm3dpy  # noqa: E402

MU0 = 4e-7 * np.pi


def main(path):
    with open(path, "rb") as f:
        n = int(np.frombuffer(f.read(8), dtype="<u8")[0])
        data = np.frombuffer(f.read(72 * n), dtype="<f8").reshape(n, 9)
    pos = np.ascontiguousarray(data[:, 0:3].T)
    mom = np.ascontiguousarray(data[:, 3:6].T)
    ref = data[:, 6:9]
    print(f"FMM3D {fmm3dpy.__name__} lfmm3d, one thread, N = {n}: per particle, median CPU (wall) time")
    print("| requested | one evaluation (from scratch = inside a solve) | e_2 | e_max |")
    print("|---|---|---|---|")
    rms = np.sqrt((ref**2).sum() / n)
    for eps in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]:
        cpu, wall = [], []
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fmm3dpy.lfmm3d(eps=eps, sources=pos, dipvec=mom, pg=2)
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - t0)
        g = out.grad.T
        c = (g * ref).sum() / (g * g).sum()
        if abs(abs(c) / MU0 - 1.0) > 1e-6 and eps <= 1e-6:
            sys.exit(f"field scale {c:.6e} is not +-mu0: check the kernel convention")
        b = np.sign(c) * MU0 * g
        d = b - ref
        e2 = np.sqrt((d**2).sum() / (ref**2).sum())
        emax = np.sqrt((d**2).sum(axis=1).max()) / rms
        us = lambda s: 1e6 * s / n  # noqa: E731
        print(
            f"| {eps:.0e} | {us(np.median(cpu)):.2f} us ({us(np.median(wall)):.2f}) | {e2:.2e} | {emax:.2e} |"
        )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
