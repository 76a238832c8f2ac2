#!/usr/bin/env bash
# Install the benchmark peers, only those that are missing (make bench; never make test):
#  * DOLFINx 0.5.2 from Debian (python3-dolfinx-real, built on the same PETSc 3.18);
#    apt-get update runs only when something is missing;
#  * scikit-fem from the package index into its own venv ($1, default build/bench-venv)
#    over Debian's Python, with numpy pinned to Debian's version so that nothing replaces
#    it (docs/platform.md: a pip numpy 2.x breaks petsc4py).
# Idempotent; with everything present it takes well under a second.
set -euo pipefail
venv=${1:-build/bench-venv}
syspy=/usr/bin/python3
packages=(python3-dolfinx-real)
missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "bench: missing Debian packages: ${missing[*]} (run as root, or apt-get install them)" >&2
    exit 1
  fi
  echo "bench: installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
if ! [ -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import skfem" 2>/dev/null; then
  echo "bench: installing scikit-fem into $venv"
  mkdir -p "$(dirname "$venv")"
  test -x "$venv/bin/python" || "$syspy" -m venv --system-site-packages "$venv"
  constraints="$(dirname "$venv")/bench-constraints.txt"
  "$syspy" -c 'import numpy, scipy; print(f"numpy=={numpy.__version__}\nscipy=={scipy.__version__}")' \
    > "$constraints"
  "$venv/bin/pip" install -q --disable-pip-version-check -c "$constraints" scikit-fem
fi
# the pin held: the venv's numpy is Debian's, and petsc4py still imports there
"$venv/bin/python" - <<'PY'
import numpy, skfem  # noqa: F401
import petsc4py.PETSc  # noqa: F401
PY
