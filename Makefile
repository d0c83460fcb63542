# SQPD cell: the entry points a user or CI needs. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help
ENV := source env.sh &&

.PHONY: help setup test demo lint typecheck unit clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-8s %s\n", $$1, $$2}'

setup:  ## create .venv, install pinned deps, build ros2_ws (idempotent; fast when nothing changed)
	@scripts/setup.sh

lint: setup  ## ruff over the whole repository
	@$(ENV) ruff check .

typecheck: setup  ## mypy over sqpd_core and sim_bridge (configured in pyproject.toml)
	@$(ENV) mypy

test: setup  ## lint + type check + the whole pytest suite (unit, sim, ROS over real Fast DDS)
	@$(ENV) ruff check . && mypy && { python -m pytest $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; fi; exit $$rc; }

# `make demo TASK=moving SEED=3 DEMO_ARGS='--processes'`: see `sqpd demo --help`.
TASK ?= singulation
SEED ?= 1
demo: setup  ## the whole cell on the simulated Franka runs TASK (default singulation), report in reports/demo/
	@$(ENV) sqpd demo --task $(TASK) --seed $(SEED) --screenshot $(DEMO_ARGS)

unit: setup  ## only the fast unit tests of sqpd_core
	@$(ENV) python -m pytest tests/unit $(PYTEST_ARGS)

clean:  ## remove build outputs (keeps .venv)
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache .ruff_cache

# Mutation testing, not part of CI: mutmut 3 (requirements/mutation.txt, installed here when
# missing) over sqpd_core/sqpd_core/dynamics and geometry, with the fast unit tests chosen in
# pyproject.toml [tool.mutmut], which says why it runs in .mutation/; mutants and results stay in
# .mutation/mutants/ (re-runs reuse them). MUTANTS narrows the run to mutant names (fnmatch), e.g.
# make mutation MUTANTS='sqpd_core.dynamics.rollout.*'; MUTMUT_CHILDREN sets the worker count.
MUTATION_DIR := .mutation
MUTMUT_CHILDREN ?= 2
.PHONY: mutation
mutation:  ## mutmut over sqpd_core dynamics + geometry (slow, not in CI; MUTANTS='glob' narrows)
	@$(ENV) { python -c "import mutmut" 2>/dev/null || pip install -r requirements/mutation.txt; }
	@mkdir -p $(MUTATION_DIR) && ln -sfn ../sqpd_core $(MUTATION_DIR)/src && \
	  for p in pyproject.toml tests docs; do ln -sfn ../$$p $(MUTATION_DIR)/$$p; done
	@$(ENV) cd $(MUTATION_DIR) && \
	  { OMP_NUM_THREADS=1 mutmut run --max-children $(MUTMUT_CHILDREN) $(MUTANTS); rc=$$?; \
	    mutmut results; exit $$rc; }
