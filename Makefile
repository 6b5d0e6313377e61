# phagompi: two commands from a bare Debian machine, or on a cluster with its modules loaded
# (docs/setup.md, Clusters).
#   make test   -- set up (once), then the lint (ruff), the serial tests (on every core, at most
#                  4) and the MPI tests on 2 ranks, then 4
#   make demo   -- set up (once), then the built-in demo scene on 2 ranks
#   make test-slurm -- (root; not in make test) jobs/*.slurm under a real single-node SLURM
#                  started on this machine (tools/slurm-test.sh; docs/cluster.md)
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
NP ?= 2
JOBS ?= $(shell n=$$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc 2>/dev/null || echo 1); echo $$(( n < 4 ? n : 4 )))
STAMP := $(VENV)/.setup-done
# each rank is one process with one thread
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
# the launcher of the MPI mpi4py was built against (tools/setup.sh writes it into the venv)
MPIEXEC = $(if $(wildcard $(VENV)/bin/mpiexec),$(VENV)/bin/mpiexec,mpirun)
# test-mpi4 starts 4 ranks in any allocation: srun (the launcher itself, or the one the venv's
# mpiexec wraps) refuses more tasks than `salloc -n 2` gave unless overcommitted; mpiexec and
# mpirun place the 4 ranks on the allocation's cores themselves
LAUNCHER = $(notdir $(firstword $(if $(filter $(VENV)/bin/mpiexec,$(MPIEXEC)),$(shell sed -n 's/^exec //p' $(VENV)/bin/mpiexec),$(MPIEXEC))))
MPIEXEC4 = $(MPIEXEC) $(if $(and $(SLURM_JOB_ID),$(filter srun,$(LAUNCHER))),--overcommit)
# Open MPI's mpirun refuses more ranks than cores, and root, without these; MPICH ignores them
export OMPI_MCA_rmaps_base_oversubscribe ?= 1
# Open MPI's mpirun forwards SIGTERM/SIGINT as SIGTERM, then SIGKILLs the ranks after this many
# seconds (its default, 1 s, is too short for the checkpoint a stopped run writes)
export OMPI_MCA_odls_base_sigkill_timeout ?= 10
ifeq ($(shell id -u),0)
export OMPI_ALLOW_RUN_AS_ROOT ?= 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM ?= 1
endif

.PHONY: setup lint test test-serial test-mpi test-mpi4 test-slurm demo bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml tools/setup.sh
	bash tools/setup.sh
	touch $@

test: setup
	$(MAKE) --no-print-directory lint
	$(MAKE) --no-print-directory test-serial
	$(MAKE) --no-print-directory test-mpi
	$(MAKE) --no-print-directory test-mpi4

# the rules of pyproject.toml's [tool.ruff] (ruff comes with the test extras)
lint: setup
	$(VENV)/bin/ruff check .

# the 1-rank suite on the machine's cores (pytest-xdist workers, at most 4: each holds 0.3 to
# 0.6 GB); tests marked `alone` run with no other beside them (tests/conftest.py); JOBS=0: in
# this one process
test-serial: setup
	$(PY) -m pytest --with-mpi -q -n $(JOBS)

# -m mpi4py: an uncaught exception on one rank aborts the job; tests/conftest.py aborts on a
# failed assert and fails the session when no MPI test ran; timeout is a last resort
test-mpi: setup
	timeout 1800 $(MPIEXEC) -n $(NP) $(PY) -m mpi4py -m pytest --with-mpi -m mpi -q -p no:cacheprovider

# the 2x2 pencil of the clusters: 4 ranks against 1, oversubscribed (MPICH needs no flag, Open
# MPI the oversubscribe variable above)
test-mpi4: setup
	timeout 600 $(MPIEXEC4) -n 4 $(PY) -m mpi4py -m pytest --with-mpi -m mpi4 -q -p no:cacheprovider tests/test_pencil4.py

# jobs/run.slurm, long-run.slurm (a checkpoint and a requeue) and sweep-array.slurm under a
# real single-node SLURM it starts here (installs slurm-wlm and munge if missing; root)
test-slurm: setup
	bash tools/slurm-test.sh $(VENV)

demo: setup
	$(MPIEXEC) -n $(NP) $(VENV)/bin/phagompi run demo --overwrite

bench: setup
	$(VENV)/bin/phagompi bench fft --n 128

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache src/*.egg-info
