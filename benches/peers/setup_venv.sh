#!/usr/bin/env bash
# Set up the peer-comparison virtual environment (LAMMPS from PyPI).
# Usage: bash benches/peers/setup_venv.sh [VENV]   (default /work/venv-peers)
# Afterwards run the peer scripts with
#   LD_LIBRARY_PATH=$VENV/lib/mpilink $VENV/bin/python benches/peers/lammps_dipole.py ...
# (lammps_dipole.py also sets LD_LIBRARY_PATH itself for its subprocesses.)
set -euo pipefail
VENV=${1:-/work/venv-peers}
# The PyPI lammps wheel links against libmpi.so.12; Debian's MPICH provides it
# as libmpich.so.12.
if ! ldconfig -p | grep -q 'libmpich.so.12'; then
    apt-get update
    apt-get install -y libmpich12
fi
MPICH=$(ldconfig -p | awk '/libmpich.so.12 /{print $NF; exit}')
MPICH=${MPICH:-/usr/lib/x86_64-linux-gnu/libmpich.so.12}
python3 -m venv "$VENV"
"$VENV/bin/pip" install --upgrade pip
"$VENV/bin/pip" install lammps numpy
mkdir -p "$VENV/lib/mpilink"
ln -sf "$MPICH" "$VENV/lib/mpilink/libmpi.so.12"
# Smoke test: the packages the comparison needs are compiled in.
LD_LIBRARY_PATH="$VENV/lib/mpilink${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" OMP_NUM_THREADS=1 \
"$VENV/bin/python" - <<'PY'
import lammps
L = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
print("LAMMPS", L.version(), "packages:", " ".join(L.installed_packages))
for p in ("DIPOLE", "KSPACE"):
    assert L.has_package(p), p + " missing"
L.close()
PY
