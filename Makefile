# SQPD cell: the entry points a user or CI needs. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help
ENV := source env.sh &&

.PHONY: help setup test lint unit clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-8s %s\n", $$1, $$2}'

setup:  ## create .venv, install pinned deps, build ros2_ws (idempotent; fast when nothing changed)
	@scripts/setup.sh

lint: setup  ## ruff over the whole repository
	@$(ENV) ruff check .

test: setup  ## lint + the whole pytest suite (unit, sim, ROS over real Fast DDS)
	@$(ENV) ruff check . && { python -m pytest $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; fi; exit $$rc; }

unit: setup  ## only the fast unit tests of sqpd_core
	@$(ENV) python -m pytest tests/unit $(PYTEST_ARGS)

clean:  ## remove build outputs (keeps .venv)
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache .ruff_cache
