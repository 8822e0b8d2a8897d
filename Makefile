# e2m2: every target that makes something is a real file, so `make` is incremental.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON_BASE ?= python3
VENV        := .venv
PY          := $(VENV)/bin/python
STAMP       := $(VENV)/.installed
KERNEL      := $(VENV)/share/jupyter/kernels/e2m2/kernel.json

PROFILE     ?= paper
# A set's folder: its runs are RESULTS/<env>/<method>/seed<k>/, its summary, figures and executed
# notebooks beside them (every set has this one layout; the profile is recorded in each run's
# config.json). `make sets` and `make verify` read every set below `results` unless RESULTS is given.
RESULTS     ?= results/$(PROFILE)
SETS_ROOT   := $(if $(filter command line environment,$(origin RESULTS)),$(RESULTS),results)
ENV_NAME    ?= Ant-2x4
METHODS     ?= e2m2 moma-td3
# The profile's seeds and final-sweep size come from e2m2/config.py (PROFILE_SEEDS,
# PROFILE_SWEEP_PREFERENCES), which imports only the standard library: make reads them at parse
# time with the venv's Python, or with python3 before .venv exists (a fresh clone).
PROFILE_PY  := $(firstword $(wildcard $(PY)) $(PYTHON_BASE))
PROFILE_SEEDS := $(shell PYTHONPATH=. $(PROFILE_PY) -c 'from e2m2.config import PROFILE_SEEDS as s; print(*s.get("$(PROFILE)", ()))' 2>/dev/null)
PROFILE_SWEEP := $(shell PYTHONPATH=. $(PROFILE_PY) -c 'from e2m2.config import PROFILE_SWEEP_PREFERENCES as s; print(s.get("$(PROFILE)", 100))' 2>/dev/null)
PROFILE_NAMES := $(shell PYTHONPATH=. $(PROFILE_PY) -c 'from e2m2.config import PROFILES; print(*PROFILES)' 2>/dev/null)
SEEDS       ?= $(PROFILE_SEEDS)
SWEEP_PREFERENCES ?= $(PROFILE_SWEEP)
# episodes per preference of the final sweep: the profile's evaluation protocol (suite: 5)
PROFILE_EPISODES := $(shell PYTHONPATH=. $(PROFILE_PY) -c 'from e2m2.config import PROFILE_DEFAULTS as d; print(d.get("$(PROFILE)", {}).get("episodes_per_preference", 1))' 2>/dev/null)
SWEEP_EPISODES ?= $(or $(PROFILE_EPISODES),1)
# steps of each rendered rollout (GIFs of the front's ends and middle, <run>/gifs/) drawn by
# 02_preference_sweep; 0 renders none
RENDER_STEPS ?= $(if $(filter smoke,$(PROFILE)),50,300)

.PHONY: help setup test test-slow lint lab bench lock clean-venv reproduce plan stop figures analysis-notebooks sets verify routing shift device-wheels
# a recipe that fails removes the target it was making (never a half-made result)
.DELETE_ON_ERROR:

help: ## list the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | sed -e 's/:.*## /\t/' | column -t -s $$'\t'

# --- environment -------------------------------------------------------------
# The venv is rebuilt only when environment.lock (or pyproject.toml) is newer than it.
# Everything in environment.lock is installed exactly and --no-deps, except torch: its version
# comes from the lock, but pip resolves its dependencies (the lock constraining those it pins),
# so PyPI's Linux x86-64 build also gets the nvidia-* CUDA libraries it needs, which the lock
# (resolved against the CPU wheel) lacks; macOS and CPU wheels need nothing more.
# `make setup TORCH_INDEX=https://download.pytorch.org/whl/cpu` takes torch from that index
# instead: a CPU-only Linux box skips the multi-GB CUDA download.
TORCH_VERSION := $(shell sed -n 's/^torch==\([^ ;#]*\).*/\1/p' environment.lock 2>/dev/null)
TORCH_INDEX   ?=
LOCK_NO_TORCH := $(VENV)/.lock-without-torch.txt
$(STAMP): environment.lock pyproject.toml
	@test -n "$(TORCH_VERSION)" || { echo "environment.lock pins no torch==<version>" >&2; exit 1; }
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	@grep -v '^torch==' environment.lock > $(LOCK_NO_TORCH)
	$(PY) -m pip install --quiet --no-deps -r $(LOCK_NO_TORCH)
	$(PY) -m pip install --quiet -c $(LOCK_NO_TORCH) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)) torch==$(TORCH_VERSION)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	@touch $@

$(KERNEL): $(STAMP)
	$(PY) -m ipykernel install --prefix $(abspath $(VENV)) --name e2m2 --display-name "Python (e2m2)" > /dev/null
	@touch $@

setup: $(STAMP) $(KERNEL) ## build .venv from environment.lock and register the `e2m2` Jupyter kernel

lint: setup ## ruff check
	$(VENV)/bin/ruff check e2m2 tests notebooks

# make test spreads its tests over one pytest-xdist worker per core (TEST_WORKERS=0: one
# process, as make test-slow runs; its battery times kills and shares one JupyterLab).
TEST_WORKERS ?= auto
ifneq ($(TEST_WORKERS),auto)
ifeq ($(shell echo '$(TEST_WORKERS)' | grep -Ex '[0-9]{1,3}'),)
$(error TEST_WORKERS=$(TEST_WORKERS) is not allowed: auto (one worker per core) or a number of workers, 0 for one process)
endif
endif
test: setup ## setup + ruff + pytest on every core (slow tests excluded: make test-slow)
	$(VENV)/bin/ruff check e2m2 tests notebooks
	$(VENV)/bin/python -m pytest -q tests -m "not slow" -n $(TEST_WORKERS)

test-slow: setup ## the slow tests (CI): the full fault battery (12 SIGKILLs, killed kernels, two makes at once), packaging
	E2M2_FAULT_KILLS=12 $(VENV)/bin/python -m pytest -q tests/test_faults.py -k sigkill
	$(VENV)/bin/python -m pytest -q tests -m slow

lab: setup ## open JupyterLab on notebooks/ with the e2m2 kernel
	$(VENV)/bin/jupyter lab notebooks/

bench: setup ## benchmarks (one core): env, eval, train, fleet, checkpoint -> results/bench/*.csv
	$(PY) -m e2m2 bench env
	$(PY) -m e2m2 bench eval
	$(PY) -m e2m2 bench train
	$(PY) -m e2m2 bench fleet
	$(PY) -m e2m2 bench checkpoint

# --- reproduce ---------------------------------------------------------------------------
# 01_train once per fleet of a method's seeds -> each run's run.json; 02_preference_sweep per run -> sweep.csv;
# 03_figures -> Figures 1, 2 and the summary. Each target is the file its notebook writes last,
# never the executed notebook (papermill writes that even when a cell fails, into
# $(RESULTS)/executed/ as a log): a failed notebook stops make with a non-zero status
# and leaves no target (run.json exists only when the training completed). run.json has no file prerequisites, so results that are shipped (or
# were made before) count as done whatever their timestamps; a run that is (re)trained drops its
# old sweep.csv and eum_sweep.csv first (unless another make completed the run meanwhile), so the sweep only needs
# run.json to exist. Two makes at once on one RESULTS train each run once: 01_train waits for
# the run's lock, then finds it complete. Rules are per file, with no
# shared temporary files, so `make -j2` trains two runs at once (one per core).
RUN_ROOT      := $(RESULTS)/$(ENV_NAME)
EXECUTED      := $(RESULTS)/executed
RUN_DIRS      := $(foreach m,$(METHODS),$(foreach s,$(SEEDS),$(RUN_ROOT)/$(m)/seed$(s)))
RUN_FILES     := $(addsuffix /run.json,$(RUN_DIRS))
SWEEP_FILES   := $(addsuffix /sweep.csv,$(RUN_DIRS))
FIGURE_FILES  := $(foreach f,figure1_hypervolume figure2_pareto_fronts figure2_pareto_fronts_all_seeds figure3_few_seeds,$(foreach x,png pdf,$(RESULTS)/figures/$(f).$(x)))
SUMMARY_FILES := $(RESULTS)/summary.csv $(RESULTS)/summary.md
# the zero-torque policy under the set's protocol: what the summary compares the fronts with
ZERO_FILE     := $(RUN_ROOT)/zero_torque.csv
# a suite run's final policy on MOMA-AC's 50 EUM weights: results/README.md's EUM beside MOMA-AC's
# (suite is e2m2.analysis.published.PROFILE; `python -m e2m2 launch` does the same for Ray/Slurm)
EUM_FILES     := $(if $(filter suite,$(PROFILE)),$(addsuffix /eum_sweep.csv,$(RUN_DIRS)))
# progress bars of long runs: one line per 30 s in the log and the executed notebook
# every papermill call runs through papermill_guard (its docstring: kernels that did not start,
# and Ctrl-C or SIGTERM passed to the kernel so that training checkpoints); `trap : TERM` makes
# bash wait for it on SIGTERM rather than die and leave it behind
PAPERMILL_GUARD := trap : TERM; TQDM_MININTERVAL=30 $(VENV)/bin/python -m e2m2.launch.papermill_guard
PAPERMILL_RUN   := $(VENV)/bin/papermill -k e2m2 --log-output --no-progress-bar
PAPERMILL       := $(PAPERMILL_GUARD) -- $(PAPERMILL_RUN)
# an analysis notebook $(1) executed into $(2), which its set ships: written without the run's
# times, so that drawing a set again gives the committed bytes where nothing changed
analysis_papermill = $(PAPERMILL_GUARD) --stable-output $(2) -- $(PAPERMILL_RUN) $(1) $(2)
# in a pattern rule with stem <method>/seed<k>
run_method     = $(patsubst %/,%,$(dir $*))
run_seed       = $(patsubst seed%,%,$(notdir $*))

# what 04_routing and 05_preference_shift (rules below) read and write
comma := ,
ROUTING_PREFERENCES ?= $(if $(filter smoke,$(PROFILE)),5,21)
ROUTING_EPISODES    ?= 1
# w switches from (0.9, 0.1) to (0.1, 0.9) half-way through the episode (1000 steps; 5 analytic)
SHIFT      ?= 0.9$(comma)0.1@0;0.1$(comma)0.9@$(if $(filter Analytic-2,$(ENV_NAME)),2,500)
SHIFT_SEED ?= $(firstword $(SEEDS))

FIGURES_DIR   := $(RESULTS)/figures
ROUTING_FILES := $(if $(filter e2m2,$(METHODS)),$(foreach f,weights training ablations,$(foreach x,png pdf,$(FIGURES_DIR)/routing_$(ENV_NAME)_$(f).$(x))))
SHIFT_FILES   := $(if $(and $(filter e2m2,$(METHODS)),$(filter moma-td3,$(METHODS)),$(SHIFT_SEED)),$(foreach x,png pdf,$(FIGURES_DIR)/preference_shift_$(ENV_NAME).$(x)))

ROUTING_RUNS := $(filter $(RUN_ROOT)/e2m2/%,$(RUN_FILES))
SHIFT_RUNS   := $(foreach m,e2m2 moma-td3,$(RUN_ROOT)/$(m)/seed$(SHIFT_SEED)/run.json)

# --- the variables, checked when make reads this file (one line, nothing run) --------------
# make splits SEEDS and METHODS at spaces only: "0,1" would be one seed (seed0,1/) to make and
# two to the plan, so commas are refused here; the plan checks every value of both.
ifneq ($(PROFILE_NAMES),)
ifneq ($(words $(PROFILE)) $(filter $(PROFILE_NAMES),$(PROFILE)),1 $(strip $(PROFILE)))
$(error PROFILE="$(PROFILE)" is not allowed: one of $(PROFILE_NAMES))
endif
endif
ifneq ($(words $(RESULTS)),1)
$(error RESULTS="$(RESULTS)" is not allowed: one folder, without spaces (default results/<PROFILE>))
endif
ifneq ($(words $(ENV_NAME)),1)
$(error ENV_NAME="$(ENV_NAME)" is not allowed: one scenario, e.g. Ant-2x4 (python -m e2m2 info lists them))
endif
ifneq ($(words $(METHODS)),$(words $(sort $(METHODS))))
$(error METHODS="$(METHODS)" is not allowed: each method once)
endif
ifneq ($(filter plan reproduce routing shift,$(MAKECMDGOALS)),)
ifeq ($(strip $(SEEDS)),)
$(error SEEDS= is not allowed: one or more seeds, e.g. SEEDS="0 1")
endif
endif
ifneq ($(findstring $(comma),$(SEEDS)),)
$(error SEEDS="$(SEEDS)" is not allowed: seeds separated by spaces, e.g. SEEDS="0 1")
endif
ifneq ($(findstring $(comma),$(METHODS)),)
$(error METHODS="$(METHODS)" is not allowed: methods separated by spaces, e.g. METHODS="e2m2 moma-td3")
endif
ifneq ($(filter-out 1,$(ALLOW_SLOW_BF16)),)
$(error ALLOW_SLOW_BF16=$(ALLOW_SLOW_BF16) is not allowed: 1, or empty (the default: no))
endif
# `make routing` and `make shift` draw from runs that exist: they never train one
ifneq ($(filter routing,$(MAKECMDGOALS)),)
ifneq ($(filter-out $(wildcard $(ROUTING_RUNS)),$(ROUTING_RUNS)),)
$(error make routing reads existing runs, and $(firstword $(filter-out $(wildcard $(ROUTING_RUNS)),$(ROUTING_RUNS))) is missing: give the set's RESULTS=, ENV_NAME= and SEEDS=, or train it with make reproduce)
endif
endif
ifneq ($(and $(SHIFT_FILES),$(filter shift,$(MAKECMDGOALS))),)
ifneq ($(filter-out $(wildcard $(SHIFT_RUNS)),$(SHIFT_RUNS)),)
$(error make shift reads existing runs, and $(firstword $(filter-out $(wildcard $(SHIFT_RUNS)),$(SHIFT_RUNS))) is missing: give the set's RESULTS=, ENV_NAME= and a SHIFT_SEED= it holds)
endif
endif

# RUNNER=ray (RAY_ADDRESS=host:port of a running cluster, else a local one) or RUNNER=slurm:
# `python -m e2m2 launch` instead of the papermill chain, with the same variables: one Ray task
# or Slurm array element per fleet, then the sweeps and figures here (e2m2/launch/cluster.py).
# LAUNCH_ARGS passes more flags (e.g. "--slurm-partition gpu --slurm-time-min 720").
RUNNER      ?= local
RAY_ADDRESS ?=
LAUNCH_ARGS ?=
ifeq ($(filter $(RUNNER),local ray slurm),)
$(error RUNNER=$(RUNNER) is not allowed: one of local, ray, slurm)
endif
ifeq ($(RUNNER),local)
reproduce: plan $(FIGURE_FILES) $(SUMMARY_FILES) $(EUM_FILES) $(ROUTING_FILES) $(SHIFT_FILES) ## PROFILE=paper|quick|smoke|suite [ENV_NAME= SEEDS= METHODS= RESULTS= FLEET_SIZE= PRECISION= ALLOW_SLOW_BF16= TOTAL_STEPS= SWEEP_PREFERENCES= SWEEP_EPISODES= RUNNER=local|ray|slurm RAY_ADDRESS=]: train, sweep, draw
	@echo "reproduce: done -> $(RESULTS)/summary.md and $(RESULTS)/figures/"
else
reproduce: | $(STAMP) $(KERNEL)
	@test -n "$(SEEDS)" || { echo "SEEDS= is not allowed: one or more seeds, e.g. SEEDS=\"0 1\" (PROFILE=$(PROFILE) gives none)" >&2; exit 2; }
	$(PY) -m e2m2 launch --backend $(RUNNER) --profile $(PROFILE) --env $(ENV_NAME) --methods "$(METHODS)" --seeds "$(SEEDS)" --results-dir $(RESULTS) --fleet-size $(or $(FLEET_SIZE),1) $(if $(PRECISION),--precision $(PRECISION)) $(if $(TOTAL_STEPS),--total-steps $(TOTAL_STEPS)) $(if $(ALLOW_SLOW_BF16),--allow-slow-bf16) $(if $(filter ray,$(RUNNER)),$(if $(RAY_ADDRESS),--ray-address $(RAY_ADDRESS))) --sweep-preferences $(SWEEP_PREFERENCES) --sweep-episodes $(SWEEP_EPISODES) $(ANALYSIS_CHECKS) $(LAUNCH_ARGS)
	@mkdir -p $(EXECUTED)
	$(if $(ROUTING_FILES),$(ROUTING_CMD))
	$(if $(SHIFT_FILES),$(SHIFT_CMD))
endif

# the values the steps after training read (02's GIFs, 04, 05), checked by the plan before any
# training rather than by their notebooks after it
ANALYSIS_CHECKS = $(if $(RENDER_STEPS),--render-steps $(RENDER_STEPS)) $(if $(ROUTING_FILES),$(if $(ROUTING_PREFERENCES),--routing-preferences $(ROUTING_PREFERENCES)) $(if $(ROUTING_EPISODES),--routing-episodes $(ROUTING_EPISODES))) $(if $(SHIFT_FILES),--shift "$(SHIFT)" --shift-seed $(SHIFT_SEED))

# the -j of this make, as its recipes see it in MAKEFLAGS (2 when none is given, or a bare -j):
# the plan estimates the wall time and the memory of that many fleets at once
PLAN_JOBS = $(or $(patsubst -j%,%,$(filter -j%,$(MAKEFLAGS))),2)
plan: | $(STAMP) $(KERNEL) ## what `make reproduce` would run (done / to do) and an estimated time
	@test -n "$(SEEDS)" || { echo "SEEDS= is not allowed: one or more seeds, e.g. SEEDS=\"0 1\" (PROFILE=$(PROFILE) gives none)" >&2; exit 2; }
	$(PY) -m e2m2 plan --profile $(PROFILE) --env $(ENV_NAME) --methods "$(METHODS)" --seeds "$(SEEDS)" --results-dir $(RESULTS) --fleet-size $(or $(FLEET_SIZE),1) $(if $(PRECISION),--precision $(PRECISION)) $(if $(TOTAL_STEPS),--total-steps $(TOTAL_STEPS)) $(if $(ALLOW_SLOW_BF16),--allow-slow-bf16) --sweep-preferences $(SWEEP_PREFERENCES) --sweep-episodes $(SWEEP_EPISODES) --jobs $(PLAN_JOBS) $(ANALYSIS_CHECKS)

# Each method's seeds train as fleets of FLEET_SIZE runs (default: all of them, one fleet per
# method, so `make -j2` keeps one fleet per core); FLEET_SIZE=1 trains run by run. A fleet is
# one 01_train call (papermill -p seeds "0 1 2") whose targets are its runs' run.json files (a
# grouped target: one recipe makes them all; runs already complete are left alone by it).
FLEET_SIZE ?= $(words $(SEEDS))
# PRECISION=bf16 trains with bf16 matmuls (fp32 master weights); empty: the profile's (fp32)
PRECISION  ?=
# TOTAL_STEPS=1000000 trains that many steps per run instead of the profile's (pair it with its
# own RESULTS= folder: a run's folder name does not say its budget)
TOTAL_STEPS ?=
# ALLOW_SLOW_BF16=1 lets PRECISION=bf16 run on a CPU without native bf16 (AMX, AVX512-BF16),
# where it is many times slower than fp32; without it such a request stops before any training
ALLOW_SLOW_BF16 ?=
OVERRIDE_PAIRS  = $(if $(PRECISION),precision=$(PRECISION);)$(if $(TOTAL_STEPS),total_steps=$(TOTAL_STEPS);)$(if $(ALLOW_SLOW_BF16),allow_slow_bf16=true;)
TRAIN_OVERRIDES = $(if $(OVERRIDE_PAIRS),-p overrides "$(OVERRIDE_PAIRS)")
FLEETS     := $(shell $(PROFILE_PY) -c 'import sys; n = max(1, int(sys.argv[1])); s = sys.argv[2:]; print(*("-".join(s[i:i + n]) for i in range(0, len(s), n)))' $(or $(FLEET_SIZE),1) $(SEEDS) 2>/dev/null)
fleet_runs  = $(foreach s,$(subst -, ,$(2)),$(RUN_ROOT)/$(1)/seed$(s)/run.json)

# .DELETE_ON_ERROR spares run.json: the training writes it itself, last, once the run is complete;
# a cell that fails after it (a plot) or a Ctrl-C there must not make the next make retrain it
.PRECIOUS: $(RUN_FILES) $(RUN_ROOT)/%/run.json
# GNU make >= 4.3 runs a fleet's recipe once for all its run.json files (a grouped target, &:).
# An older make (macOS ships 3.81) would start it once per run, and with -j the copies would
# hold job slots waiting on the runs' locks while other fleets wait: there each run.json after
# the fleet's first waits for the first (order-only) and trains only if it is still missing.
# GROUPED_TARGETS= (empty) takes that path on any make (the tests do).
GROUPED_TARGETS ?= $(filter grouped-target,$(.FEATURES))
define fleet_rule
$(call fleet_runs,$(1),$(2)) $(if $(GROUPED_TARGETS),&:,:) | plan $(STAMP) $(KERNEL)
	@mkdir -p $(EXECUTED)
	@$(foreach f,$(call fleet_runs,$(1),$(2)),test -f $(f) || rm -f $(dir $(f))sweep.csv $(dir $(f))eum_sweep.csv;)
	$(if $(GROUPED_TARGETS),,test -f $$@ || {) $(PAPERMILL) notebooks/01_train.ipynb $(EXECUTED)/01_train_$(1)_seeds$(2).ipynb -p method $(1) -p seeds "$(subst -, ,$(2))" -p profile $(PROFILE) -p results_dir $(RESULTS) -p env $(ENV_NAME) $(TRAIN_OVERRIDES) || exit 1 $(if $(GROUPED_TARGETS),,; })
	@$(foreach f,$(call fleet_runs,$(1),$(2)),test -f $(f) || { echo "01_train finished without writing $(f)" >&2; exit 1; };)
$(if $(GROUPED_TARGETS),,$(if $(word 2,$(call fleet_runs,$(1),$(2))),$(wordlist 2,$(words $(call fleet_runs,$(1),$(2))),$(call fleet_runs,$(1),$(2))): | $(firstword $(call fleet_runs,$(1),$(2)))))
endef
$(foreach m,$(METHODS),$(foreach f,$(FLEETS),$(eval $(call fleet_rule,$(m),$(f)))))

# any other single run, e.g. `make results/quick/Ant-2x4/e2m2/seed7/run.json`: a fleet of one
$(RUN_ROOT)/%/run.json: | plan $(STAMP) $(KERNEL)
	@mkdir -p $(EXECUTED)
	@test -f $@ || rm -f $(@D)/sweep.csv $(@D)/eum_sweep.csv
	$(PAPERMILL) notebooks/01_train.ipynb $(EXECUTED)/01_train_$(run_method)_seed$(run_seed).ipynb -p method $(run_method) -p seed $(run_seed) -p profile $(PROFILE) -p results_dir $(RESULTS) -p env $(ENV_NAME) $(TRAIN_OVERRIDES) || exit 1
	@test -f $@ || { echo "01_train finished without writing $@" >&2; exit 1; }

$(RUN_ROOT)/%/sweep.csv: | $(RUN_ROOT)/%/run.json
	@mkdir -p $(EXECUTED)
	$(PAPERMILL) notebooks/02_preference_sweep.ipynb $(EXECUTED)/02_preference_sweep_$(run_method)_seed$(run_seed).ipynb -p run_dir $(@D) -p n_preferences $(SWEEP_PREFERENCES) -p episodes_per_preference $(SWEEP_EPISODES) -p render_steps $(RENDER_STEPS) || { rm -f $@; exit 1; }
	@test -f $@ || { echo "02_preference_sweep finished without writing $@" >&2; exit 1; }

define draw_figures
@test -d $(RESULTS) || { echo "RESULTS=$(RESULTS) is not allowed: $$(test -e $(RESULTS) && echo 'it is a file' || echo 'no such folder'); a set's folder, e.g. results/quick" >&2; exit 2; }
@mkdir -p $(EXECUTED)
$(call analysis_papermill,notebooks/03_figures.ipynb,$(EXECUTED)/03_figures.ipynb) -p results_dir $(RESULTS) || { rm -f $(FIGURE_FILES) $(SUMMARY_FILES); exit 1; }
endef

# one run's 250 rollouts (under a minute on a core); a stored file is kept; a run trained
# elsewhere without its policy.pt has nothing to roll out (said, not an error)
$(RUN_ROOT)/%/eum_sweep.csv: | $(RUN_ROOT)/%/run.json $(STAMP)
	@if test -f $(@D)/policy.pt; then $(PY) -m e2m2 moma-ac-eum --results-dir $(@D) --no-progress; else echo "$(@D): no policy.pt, so no rollouts on MOMA-AC's EUM weights here" >&2; fi

# after the sweeps (their number of preferences is the protocol): again when a sweep is newer,
# which adds a front size the file lacks (a method added to the set) and leaves its bytes
# otherwise; the touch only dates it
$(ZERO_FILE): $(SWEEP_FILES) | $(STAMP)
	$(PY) -m e2m2 zero-torque --results-dir $(RESULTS) --no-progress && touch $@

ifneq ($(GROUPED_TARGETS),)
$(FIGURE_FILES) $(SUMMARY_FILES) &: $(RUN_FILES) $(SWEEP_FILES) $(ZERO_FILE) | plan $(STAMP) $(KERNEL)
	$(draw_figures)
else
# GNU make < 4.3 has no grouped targets: summary.md (written last) stands for the group
$(filter-out %/summary.md,$(FIGURE_FILES) $(SUMMARY_FILES)): $(RESULTS)/summary.md
$(RESULTS)/summary.md: $(RUN_FILES) $(SWEEP_FILES) $(ZERO_FILE) | plan $(STAMP) $(KERNEL)
	$(draw_figures)
endif

# --- beyond the paper: what the router learned (04), preferences that change mid-episode (05) --
# 04_routing reads every E2M2 seed of the env (router weights over the simplex, router statistics
# over training, expert ablations over ROUTING_PREFERENCES preferences x ROUTING_EPISODES); 05
# runs the SHIFT schedule on seed SHIFT_SEED of E2M2 and MOMA-TD3 side by side. Both are part
# of `make reproduce` when METHODS has what they read; their targets are their figures.
ROUTING_CMD = $(call analysis_papermill,notebooks/04_routing.ipynb,$(EXECUTED)/04_routing_$(ENV_NAME).ipynb) -p results_dir $(RESULTS) -p env $(ENV_NAME) -p n_preferences $(ROUTING_PREFERENCES) -p episodes_per_preference $(ROUTING_EPISODES) || { rm -f $(ROUTING_FILES); exit 1; }
SHIFT_CMD   = $(call analysis_papermill,notebooks/05_preference_shift.ipynb,$(EXECUTED)/05_preference_shift_$(ENV_NAME).ipynb) -p results_dir $(RESULTS) -p env $(ENV_NAME) -p seed $(SHIFT_SEED) -p shift "$(SHIFT)" || { rm -f $(SHIFT_FILES); exit 1; }
define routing_recipe
@mkdir -p $(EXECUTED)
$(ROUTING_CMD)
endef
define shift_recipe
@mkdir -p $(EXECUTED)
$(SHIFT_CMD)
endef
ifneq ($(GROUPED_TARGETS),)
ifneq ($(ROUTING_FILES),)
$(ROUTING_FILES) &: $(ROUTING_RUNS) | plan $(STAMP) $(KERNEL)
	$(routing_recipe)
endif
ifneq ($(SHIFT_FILES),)
$(SHIFT_FILES) &: $(SHIFT_RUNS) | plan $(STAMP) $(KERNEL)
	$(shift_recipe)
endif
else
# GNU make < 4.3: the last file a notebook writes (its PDF) stands for the group
ifneq ($(ROUTING_FILES),)
$(filter-out $(lastword $(ROUTING_FILES)),$(ROUTING_FILES)): $(lastword $(ROUTING_FILES))
$(lastword $(ROUTING_FILES)): $(ROUTING_RUNS) | plan $(STAMP) $(KERNEL)
	$(routing_recipe)
endif
ifneq ($(SHIFT_FILES),)
$(firstword $(SHIFT_FILES)): $(lastword $(SHIFT_FILES))
$(lastword $(SHIFT_FILES)): $(SHIFT_RUNS) | plan $(STAMP) $(KERNEL)
	$(shift_recipe)
endif
endif

routing: $(ROUTING_FILES) ## 04_routing for ENV_NAME of the set RESULTS (E2M2's routers, ablations) from existing runs
shift: $(SHIFT_FILES) ## 05_preference_shift for ENV_NAME of the set RESULTS (SHIFT= schedule, SHIFT_SEED=) from existing runs

sets: | $(STAMP) ## one table of every shipped set (a folder with summary.md) under RESULTS (default: results) -> RESULTS/README.md
	$(PY) -m e2m2 sets --results-dir $(SETS_ROOT)

# STOP_ARGS=--one-at-a-time writes the checkpoints one after the other
stop: | $(STAMP) ## stop what trains below RESULTS (any runner here: make, JupyterLab, the CLI), each process after its checkpoint, and say the step each fleet reached
	$(PY) -m e2m2 stop --results-dir $(RESULTS) $(STOP_ARGS)

verify: | $(STAMP) ## sweep every shipped policy of RESULTS (one set, or every set below it; default: results) again here and compare with the stored sweeps -> local/<set>/verify.csv
	$(PY) -m e2m2 verify --results-dir $(SETS_ROOT)

# The analysis notebooks of a set executed with their outputs (figures and tables inline), shipped
# with the set so that a reader sees its analysis on the repository's page without running
# anything: 03 always, 04 where the set stores its routing tables, 05 where it stores both
# methods' shift episodes. Each shows the set's stored results; none recomputes over them.
analysis-notebooks: | $(STAMP) $(KERNEL) ## execute 03, 04 and 05 on a set (RESULTS= ENV_NAME=) into RESULTS/executed/ with their outputs
	@mkdir -p $(EXECUTED)
	$(call analysis_papermill,notebooks/03_figures.ipynb,$(EXECUTED)/03_figures.ipynb) -p results_dir $(RESULTS)
	if [ -f $(RESULTS)/routing_$(ENV_NAME)_weights.csv ]; then $(ROUTING_SHOW); fi
	if [ -f $(RUN_ROOT)/e2m2/seed$(SHIFT_SEED)/shift.csv ] && [ -f $(RUN_ROOT)/moma-td3/seed$(SHIFT_SEED)/shift.csv ]; then $(SHIFT_SHOW); fi
ROUTING_SHOW = $(call analysis_papermill,notebooks/04_routing.ipynb,$(EXECUTED)/04_routing_$(ENV_NAME).ipynb) -p results_dir $(RESULTS) -p env $(ENV_NAME) -p n_preferences $(ROUTING_PREFERENCES) -p episodes_per_preference $(ROUTING_EPISODES)
SHIFT_SHOW   = $(call analysis_papermill,notebooks/05_preference_shift.ipynb,$(EXECUTED)/05_preference_shift_$(ENV_NAME).ipynb) -p results_dir $(RESULTS) -p env $(ENV_NAME) -p seed $(SHIFT_SEED) -p shift "$(SHIFT)"

figures: | $(STAMP) $(KERNEL) ## redraw Figures 1, 2 and the summary of the set RESULTS from existing results (seconds)
	$(draw_figures)

# A bare GPU machine (Python 3.12, torch, numpy, pandas) lacks MuJoCo and the MO tooling:
# bench/device_check.sh installs these wheels from .whl/ (versions from environment.lock).
DEVICE_WHEELS := mujoco absl-py etils glfw PyOpenGL gymnasium gymnasium-robotics pettingzoo \
                 moocore cffi pycparser cloudpickle Farama-Notifications typing_extensions \
                 Jinja2 MarkupSafe platformdirs
device-wheels: ## download the wheels bench/device_check.sh needs on a bare GPU machine into .whl/
	mkdir -p .whl
	$(PY) -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 \
	  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
	  --platform manylinux2014_x86_64 --platform any -d .whl \
	  $(foreach p,$(DEVICE_WHEELS),$(shell grep -i '^$(p)==' environment.lock))

lock: ## re-resolve requirements.in into environment.lock (in a throw-away venv)
	rm -rf .lock-venv && $(PYTHON_BASE) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet -r requirements.in
	{ echo '# Every package of the resolved set, pinned exactly. Regenerate with `make lock`.'; \
	  .lock-venv/bin/pip freeze --all --exclude-editable | grep -v "^pip==" | sed -e 's/^torch==\(.*\)+cpu$$/torch==\1/'; } > environment.lock
	rm -rf .lock-venv
	@echo "environment.lock: $$(grep -c '==' environment.lock) packages pinned"

clean-venv: ## remove .venv
	rm -rf $(VENV)
