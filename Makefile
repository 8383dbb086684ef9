# Set-up and entry points.  `make run` and `make test` create .venv/ when it is missing.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
DEPS    := "lammps[mpi]==2025.7.22.4.0" mpich mpi4py numpy scipy h5py matplotlib tqdm threadpoolctl \
           pytest pytest-xdist hypothesis mpmath MDAnalysis nbclient nbformat ipykernel scikit-build-core cmake ninja \
           "jax[cpu]"
STAMP   := $(VENV)/.deps-stamp
SOURCES := $(wildcard lammps_plugin/*.cpp lammps_plugin/*.h lammps_plugin/CMakeLists.txt \
           pyworkflow/*.py pyworkflow/*/*.py) pyproject.toml
SCENE   ?= inputs/scenes/droplet-2d-small.toml
NAME    := $(basename $(notdir $(SCENE)))
OUT     ?= out

.PHONY: install run test bench bench-engines demo-lmp clean mutations

$(STAMP): Makefile
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q $(DEPS)
	touch $(STAMP)

$(VENV)/.install-stamp: $(STAMP) $(SOURCES)
	$(VPY) -m pip install -q --no-build-isolation --no-deps .
	touch $@

install: $(VENV)/.install-stamp

# Main job: the minimum action path of the small default scene, its file and figures.
run: install
	mkdir -p $(OUT)
	$(VPY) -m pyworkflow path $(SCENE) -o $(OUT)/$(NAME).h5
	$(VPY) -m pyworkflow report $(OUT)/$(NAME).h5

# A plain LAMMPS run with the pair style: a 2D droplet relaxing in its vapor.
demo-lmp: install
	mkdir -p $(OUT) && cd $(OUT) && $(abspath $(VENV))/bin/lmp -in $(abspath inputs/in.droplet2d) -log none

# The test suite (what CI runs), on both cores (pytest-xdist; TESTJOBS=1 runs it serially).
TESTJOBS ?= 2
test: install
	$(VENV)/bin/pytest -q -n $(TESTJOBS) --dist loadgroup tests

# Benchmarks (analysis/PERF.md); BENCH=--scenes adds every scene's converged run (~15 min).
bench: install
	$(VPY) analysis/bench_pair.py
	$(VPY) analysis/bench_path.py $(BENCH)

# The image engines at fixed positions: LAMMPS multi-image against the array engine (JAX),
# ARGS e.g. "--n 2500 10000 40000 --images 16 32 --device gpu" (analysis/bench_engines.py).
bench-engines: install
	$(VPY) analysis/bench_engines.py $(ARGS)

# Mutation check (not in CI): plants each bug of analysis/mutations.toml in a temporary
# copy and runs its mapped tests; fails if one survives.  ARGS=--all: the whole suite.
mutations: install
	$(VPY) analysis/mutations.py $(ARGS)

clean:
	rm -rf build $(VENV)/.install-stamp
