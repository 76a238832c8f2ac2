#!/usr/bin/env bash
# Install the Debian packages pcaps needs, but only those that are missing
# (apt-get update runs only then).  Idempotent; a second call takes well under a second.
# libopenblas0-serial replaces Debian's reference BLAS under MUMPS and numpy (the
# acoustic factorizations run 4x faster); serial, because pcaps parallelizes with MPI
# ranks and a threaded BLAS in every rank would oversubscribe the cores.
set -euo pipefail
packages=(
  python3-petsc4py python3-petsc4py-real libpetsc-real-dev python3-mpi4py openmpi-bin
  python3-gmsh python3-h5py-mpi python3-meshio python3-dev python3-venv python3-pip gcc
  python3-matplotlib python3-pandas python3-scipy python3-sympy python3-pytest python3-pytest-mpi
  python3-pytest-timeout libopenblas0-serial
)
missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "pcaps: missing Debian packages: ${missing[*]}" >&2
  echo "pcaps: run as root (or: sudo apt-get install ${missing[*]})" >&2
  exit 1
fi
echo "pcaps: installing Debian packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
