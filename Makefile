# Set-up and entry points.  `make run` and `make test` create .venv/ when it is missing.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
DEPS    := "lammps[mpi]==2025.7.22.4.0" mpich mpi4py numpy scipy h5py matplotlib tqdm \
           pytest MDAnalysis scikit-build-core cmake ninja
STAMP   := $(VENV)/.deps-stamp
SOURCES := $(wildcard lammps_plugin/*.cpp lammps_plugin/*.h lammps_plugin/CMakeLists.txt \
           pyworkflow/*.py) pyproject.toml
SCENE   ?= inputs/scenes/droplet-2d-small.toml

.PHONY: install run test bench clean

$(STAMP):
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q $(DEPS)
	touch $(STAMP)

$(VENV)/.install-stamp: $(STAMP) $(SOURCES)
	$(VPY) -m pip install -q --no-build-isolation --no-deps .
	touch $@

install: $(VENV)/.install-stamp

# Main job on the small default scene.
run: install
	$(VENV)/bin/lmp -in inputs/in.droplet2d -log none

# The test suite (what CI runs).
test: install
	$(VENV)/bin/pytest -q tests

bench: install
	$(VPY) analysis/bench_pair.py

clean:
	rm -rf build $(VENV)/.install-stamp
