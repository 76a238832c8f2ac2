# pcaps: the two commands that do everything on a fresh Debian 12 machine (as root):
#   make demo   install what is missing, build the kernels, run the demo scene, write plots
#   make test   the same set-up, then lint, the whole suite serially and on 2 MPI ranks
# Both are idempotent; with nothing to install the set-up takes a few seconds.

SHELL := /bin/bash
SYSPY := /usr/bin/python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
# keep OpenMPI quiet on machines without high-speed networks
export OMPI_MCA_btl := self,vader,tcp
export OMPI_MCA_btl_vader_single_copy_mechanism := none
MPIRUN := mpirun -n 2 --oversubscribe
KERNELS := $(wildcard csrc/*.pyx csrc/*.pxd)
STAMP := build/stamps

.PHONY: all setup kernels demo test test-serial test-mpi lint verify bench clean distclean

all: demo

$(STAMP):
	@mkdir -p $(STAMP)

# 1. Debian packages (PETSc 3.18 + petsc4py, MPI, gmsh, h5py-mpi, ...): only if missing
system: | $(STAMP)
	@scripts/setup-debian.sh

# 2. the venv over Debian's Python, with Cython >= 3, the linters and pytest-xdist; numpy
#    and pytest pinned to Debian's so that pip never replaces them (docs/platform.md)
$(STAMP)/venv: requirements-dev.txt | $(STAMP)
	@test -x $(PY) || $(SYSPY) -m venv --system-site-packages $(VENV)
	@$(SYSPY) -c 'import numpy, pytest; print(f"numpy=={numpy.__version__}\npytest=={pytest.__version__}")' > build/constraints.txt
	@$(PIP) install -q --disable-pip-version-check -c build/constraints.txt -r requirements-dev.txt
	@touch $@

# 3. the project (editable, no build isolation, against the system petsc4py) + kernels
$(STAMP)/kernels: $(STAMP)/venv setup.py pyproject.toml $(KERNELS)
	@$(PIP) install -q --disable-pip-version-check --no-build-isolation --no-deps -e .
	@touch $@

setup: system
	@$(MAKE) --no-print-directory $(STAMP)/kernels

kernels: setup

# the main job on a coarse mesh (scenes/demo.toml, about 1-3 minutes); plots in runs/demo/plots
demo: setup
	$(VENV)/bin/pcaps run scenes/demo.toml -o runs/demo --force

lint: setup
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/mypy
	PATH=$(CURDIR)/$(VENV)/bin:$$PATH cython-lint --max-line-length 100 csrc

# each test is bounded by pytest-timeout (pyproject.toml: 600 s, thread method); the run
# as a whole too, for a hang the plugin cannot end (inside a C call holding the GIL).
# The serial tests run in two single-rank processes at once (pytest-xdist, a test module
# on one process so that its fixtures are made once): 620 s instead of 1110 s on 2 cores
test-serial: setup
	timeout -k 60 3600 $(PY) -m pytest -q -p no:cacheprovider -n 2 --dist loadfile --durations=15

# the whole suite again on 2 ranks; tests marked mpi compare with the serial result.
# A rank left waiting would hang CI: each test is bounded (pytest-timeout ends the rank,
# and mpirun the job) and so is the run (SIGKILL 60 s after its SIGTERM).
test-mpi: setup
	timeout -k 60 1800 $(MPIRUN) $(PY) -m pytest -q -p no:cacheprovider --with-mpi --durations=10

test: lint test-serial test-mpi

verify: setup
	$(VENV)/bin/pcaps verify fem

# benchmarks (issue 6): the peers (DOLFINx from Debian, scikit-fem in its own venv) are
# installed here only when missing, never by make test; BENCH_ARGS go to the harness
# (e.g. BENCH_ARGS="--sizes 0.05 0.025 --skip-solvers")
BENCH_VENV := build/bench-venv
BENCH_ARGS ?=
.PHONY: bench-peers
bench-peers:
	@bench/install-peers.sh $(BENCH_VENV)

bench: setup bench-peers
	$(PY) bench/harness.py --skfem-python $(BENCH_VENV)/bin/python $(BENCH_ARGS)

clean:
	rm -rf build src/pcaps/_kernels/*.so csrc/*.c

distclean: clean
	rm -rf $(VENV) runs
