# Two commands a new user needs: `make demo` and `make test`. Each creates .venv when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
VIEW_STAMP := $(VENV)/.view

.PHONY: demo test bench lint results clean

# the package with its test tools, then the example method of its own package (examples/spiral-method),
# whose tests `make test` runs beside ours; then numba's cache filled once (uavsearch.sim.warm), so
# that the agents of a first mission do not each compile the kernels at once
$(STAMP): pyproject.toml examples/spiral-method/pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -m pip install --quiet -e examples/spiral-method
	$(BIN)/python -m uavsearch.sim.warm
	touch $(STAMP)

# what only the tests need beyond that: Rerun for the view and Playwright for its browser test, and
# Debian's chromium (installed as root where it is missing; elsewhere the browser test says why not)
$(VIEW_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,view,browser]'
	test -x /usr/bin/chromium || [ "$$(id -u)" != 0 ] || (apt-get install -y -q chromium >/dev/null 2>&1 || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium >/dev/null 2>&1)) || true
	touch $(VIEW_STAMP)

demo: $(STAMP)
	$(BIN)/uavsearch mission --agents 4 --panel A --seed 3 --profile radio --speed 50 --out out/demo

# the view extras are installed here, so a view test may not skip for want of them (Chromium may:
# it is installed only as root). pytest-xdist shares the suite between one worker per core (at most
# 4): every test that flies real Zenoh runs on one of them, in order, and the others take the rest
# (conftest.py); `pytest` alone runs it all in this process
test: lint $(VIEW_STAMP)
	UAVSEARCH_VIEW_REQUIRED=1 $(BIN)/python -m pytest -q -n auto --maxprocesses 4 --dist loadgroup

# docs/results.md: Tables 5 and 6 (all eight methods), Tables 7 and 8, the stress table, the loss sweep, the three runtimes, Zenoh missions under
# faults, 1000 swarm seeds for both protocols and both termination rules on 2000 missions (34 to about 60 minutes on a 2-core
# machine); agents/tools/results_page.py writes the page
results: $(STAMP)
	$(BIN)/uavsearch compare --panel both --scenes 50 --methods all --seed 1 --out out/results/compare --quiet
	$(BIN)/uavsearch stress --runtime async --profiles ideal,lossy-10,lossy-30,bursty,laggy,partition,radio --protocols paper,robust --scenes 100 --seed 9 --out out/results/stress --quiet
	$(BIN)/uavsearch stress --runtime async --loss-sweep 0:0.5:0.1 --protocols paper,robust --scenes 30 --seed 9 --out out/results/sweep --quiet
	$(BIN)/uavsearch fidelity --panel A --scenes 50 --zenoh-scenes 10 --seed 1 --json out/results/fidelity.json --quiet
	$(BIN)/uavsearch stress --runtime zenoh --profiles lossy-30,bursty --protocols paper,robust --scenes 3 --seed 9 --out out/results/zenoh --quiet
	$(BIN)/uavsearch swarm --seeds 1000 --protocols robust,paper --out out/results/swarm --quiet
	$(BIN)/uavsearch stress --runtime async --profiles ideal,lossy-10,lossy-30,bursty,gilbert-elliott,laggy,constant-30ms,corrupt,partition,radio --protocols robust --scenes 100 --seed 9 --termination both --out out/results/termination --quiet
	$(BIN)/uavsearch study sensitivity --reps 20 --seed 1 --workers 2 --out out/results/sensitivity --quiet
	$(BIN)/uavsearch study scalability --reps 20 --seed 1 --workers 2 --out out/results/scalability --quiet
	$(BIN)/uavsearch study ablation --reps 50 --seed 1 --workers 2 --out out/results/ablation --quiet
	$(BIN)/python -m uavsearch.agents.tools.results_page out/results docs/results.md

bench: $(STAMP)
	$(BIN)/uavsearch bench

# ruff (lint and format) and a plain mypy, which checks uavsearch with its subpackages sim, cli,
# transport, agents and testing (see [tool.mypy] in pyproject.toml), then the example method and its
# tests; `make test` runs it first
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/mypy examples/spiral-method

clean:
	rm -rf $(VENV) out .pytest_cache
