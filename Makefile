# aerofdc — `make run` installs everything and runs the pipeline; `make test` runs the tests.
SHELL := /bin/bash
PROFILE ?= cpu
# uv from PATH, or installed from PyPI into .tools/ on a fresh machine
UV ?= $(shell command -v uv 2>/dev/null || echo .tools/bin/uv)
RUN := $(UV) run --frozen

.PHONY: help install params run generalize fidelity ablate lint test test-fast bench bench-deploy bench-gpu ship ui clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'
	@echo "  PROFILE=smoke|cpu|paper picks the profile of make run (default cpu)"

.tools/bin/uv:
	python3 -m pip install --quiet --target .tools uv

.venv/.installed: pyproject.toml uv.lock | $(UV)
	$(UV) sync --frozen --compile-bytecode
	touch $@

# --compile-bytecode: where PYTHONDONTWRITEBYTECODE is set (it is on this project's machines)
# Python never caches what it compiles, and every process compiled torch, Lightning and MLflow
# again: `import lightning` 19.5 s against 6.4 s from the installed bytecode
install: .venv/.installed ## install uv and every dependency from uv.lock into .venv

# where make params writes (DVC reads params.yaml; the tests write elsewhere)
PARAMS_FILE ?= params.yaml
params: install ## regenerate params.yaml from conf/ (the default profile, cpu)
	$(RUN) python -m aerofdc.params --profile cpu -o $(PARAMS_FILE)

# The workspace's params.yaml is only ever the cpu profile's composition, so no run, however it
# ends (Ctrl-C included), can leave it holding another: the cpu profile runs as `dvc repro` in
# the workspace; another profile as a DVC experiment in a temporary copy of the project
# (`dvc exp run --temp`: DVC's Hydra composition writes the copy's params.yaml), whose results
# `dvc exp show` lists and `dvc exp apply NAME` brings in. Every section is checked first.
ifeq ($(PROFILE),cpu)
REPRO = $(RUN) python -m aerofdc.params --profile cpu -o params.yaml && $(RUN) dvc repro
else
REPRO = $(RUN) python -m aerofdc.params --profile $(PROFILE) >/dev/null && \
	$(RUN) dvc exp run --temp -S profile=$(PROFILE)
endif

run: install ## run the pipeline through gradcam (dvc repro gradcam) on PROFILE (default cpu)
	$(REPRO) gradcam

generalize: install ## random vs grouped vs leave-one-aircraft-out, baselines, fresh flights (after make run)
	$(REPRO) generalize

# FIDELITY: overrides of the trials' recipe (tune.epochs=4 tune.train_fraction=0.5), or of prune.*
FIDELITY ?=
fidelity: install ## does a tuning trial rank the pruning ratios as a full re-training does? -> reports/prune/fidelity.csv (after make run)
	$(RUN) python -m aerofdc.studies.fidelity $(FIDELITY)

ablate: install ## one factor at a time on fold 0 (data and training settings) -> reports/ablation.md (about 2 h)
	$(RUN) python -m aerofdc.studies.ablation

# Tables 4, 5 and the generalize splits under SEEDS training seeds (train.seed) and SEEDS
# simulation seeds (simulate.seed with inject.seed), each seed a DVC experiment on PROFILE
# (`dvc exp run --temp`, one after another; docs/experiments.md), then their spread.
# SPREAD: the kinds of seed; SPREAD_STAGES: the stages each experiment runs to;
# SPREAD_STAGES_FOR: a kind's own, e.g. simulate=compare,evaluate (a simulation seed reruns
# every stage: its generalize is the costliest part).
SEEDS ?= 3
SPREAD ?= train simulate
SPREAD_STAGES ?= compare evaluate generalize
SPREAD_STAGES_FOR ?=
.PHONY: spread
spread: install ## Tables 4, 5 and generalize over seeds -> reports/spread.csv (cpu: hours)
	$(RUN) python -m aerofdc.studies.spread --profile $(PROFILE) --seeds $(SEEDS) --kinds $(SPREAD) --stages $(SPREAD_STAGES) $(addprefix --stages-for ,$(SPREAD_STAGES_FOR))
	$(RUN) python -m aerofdc.report.spread

.PHONY: results
results: install ## regenerate the README's and docs' result blocks from reports/
	$(RUN) python -m aerofdc.report.results

lint: install ## ruff (rules and formatting), then mypy, over src, tests, pipelines and benchmarks
	$(RUN) ruff check src tests pipelines benchmarks
	$(RUN) ruff format --check src tests pipelines benchmarks
	$(RUN) mypy

# pytest-xdist: TEST_WORKERS processes, each module's tests on one, handed out in the order
# tests/conftest.py gives them (--no-loadscope-reorder: not largest first), so that one process
# builds the smoke pipeline while the other runs the tests that need none. TEST_WORKERS=0: one.
TEST_WORKERS ?= 2
PYTEST = $(RUN) pytest -q -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder
test: install ## run the test suite (unit tests and a smoke-profile end-to-end run)
	$(PYTEST)

test-fast: install ## the tests that run no pipeline stage (not marked slow): the edit loop
	$(PYTEST) -m "not slow"

# BENCH_ARGS=--quick: each benchmark at its smallest size, a check that it runs
BENCH_ARGS ?=
bench: install ## print simulation, stacking, gather, training, pruned-latency, deployment-path and detect-at-length numbers on this machine
	$(RUN) python benchmarks/bench_data.py $(BENCH_ARGS)
	$(RUN) python benchmarks/bench_train.py $(BENCH_ARGS)
	$(RUN) python benchmarks/bench_prune.py $(BENCH_ARGS)
	$(RUN) python benchmarks/bench_deploy.py $(BENCH_ARGS)
	$(RUN) python benchmarks/bench_detect.py $(BENCH_ARGS)

bench-deploy: install ## every pruned net on torch eager, channels_last, compile, ONNX Runtime fp32 and int8 -> reports/deploy.csv (after make run)
	$(RUN) python benchmarks/bench_deploy.py --out reports/deploy.csv $(BENCH_ARGS)

bench-gpu: install ## the GPU check: paper net at fp32/bf16 x channels_last, images/s, paper epoch time
	$(RUN) python benchmarks/bench_train.py --gpu $(BENCH_ARGS)

ship: install ## copy the registered pruned net into the package as `aerofdc detect`'s default (after make run; commit src/aerofdc/deploy/default/)
	$(RUN) python -m aerofdc.deploy.shipped

UI_PORT ?= 5000
ui: install ## serve the MLflow UI of the tracking URI on 127.0.0.1:5000 (the runs: the link it prints)
	@exec $(RUN) aerofdc ui --port $(UI_PORT)

clean: ## remove pipeline outputs (data/, reports/ figures are rebuilt by make run)
	rm -rf data outputs multirun
