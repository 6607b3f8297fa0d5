# blindloc: `make demo` runs the main job on a shipped map, `make test` passes the tests.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# Every package `make test` and `make demo` install, at one version, with its hashes.
LOCK   := requirements/lock.txt
# pytest's worker processes (pytest-xdist): one per core. worksteal hands each worker a block
# of consecutive tests (a file's shared setup is built once) and lets an idle one take over.
JOBS   ?= auto

.PHONY: demo test lint bench results figures lock test-latest test-oldest clean

# A new lock (or pyproject.toml) means a new venv: nothing left over from an older install.
# The lock is installed hash-checked and without resolving anything (--no-deps), then
# blindloc itself, editable, by the locked hatchling with no index at all. --no-compile:
# byte-compiling every module of every package up front took 13 of the install's 33 s
# here; Python compiles the few that are imported when they are.
$(STAMP): $(LOCK) pyproject.toml
	@rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	@echo "installing the locked versions into $(VENV) (log: $(VENV)/install.log)"
	@{ $(BIN)/python -m pip install --no-compile --require-hashes --no-deps -r $(LOCK) && \
	   $(BIN)/python -m pip install --no-deps --no-build-isolation --no-index -e . && \
	   $(BIN)/python -m pip check; } > $(VENV)/install.log 2>&1 || \
	  { cat $(VENV)/install.log; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	@mkdir -p out
	cd out && ../$(BIN)/blindloc demo

# The checks of `make lint` and `make test` (and test-latest's), in the venv whose bin is $(1).
define lints
	$(1)/ruff check blindloc tests benchmarks requirements
	MYPY_CACHE_DIR=$(1)/../.mypy_cache $(1)/mypy blindloc
	$(1)/lint-imports
endef
define checks
	$(call lints,$(1))
	$(1)/python -m pytest -n $(JOBS) --dist worksteal
endef

lint: $(STAMP)
	$(call lints,$(BIN))

test: $(STAMP)
	$(call checks,$(BIN))

# Tomorrow's releases, today: a throwaway venv with the newest version of everything (no
# lock), the same checks. Not part of `make test`: it is how drift shows before users hit it.
test-latest:
	rm -rf .venv-latest && $(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install -q --upgrade pip
	.venv-latest/bin/python -m pip install -q -e '.[dev]'
	.venv-latest/bin/python requirements/versions.py drift $(LOCK)
	$(call checks,.venv-latest/bin)

# The oldest versions pyproject.toml admits: every direct dependency at exactly its lower
# bound (the rest as pip resolves them), the tests run. A bound that fails here is raised.
test-oldest:
	rm -rf .venv-oldest && $(PYTHON) -m venv .venv-oldest
	.venv-oldest/bin/python -m pip install -q --upgrade pip
	$(PYTHON) requirements/versions.py lower-bounds pyproject.toml > .venv-oldest/oldest.txt
	.venv-oldest/bin/python -m pip install -q -c .venv-oldest/oldest.txt -e '.[dev]'
	.venv-oldest/bin/python -m pytest -n $(JOBS) --dist worksteal

# Refresh the lock: the newest releases pyproject.toml admits, resolved on PyPI alone (this
# machine's pip configuration, with its local indexes, is left out), for Python $(PYTHON).
lock:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --require-hashes -r requirements/tools.txt
	PIP_CONFIG_FILE=/dev/null .venv-lock/bin/pip-compile --upgrade --quiet --extra dev \
	  --all-build-deps --generate-hashes --allow-unsafe --strip-extras --no-emit-index-url \
	  --no-emit-find-links --output-file $(LOCK) pyproject.toml
	PIP_CONFIG_FILE=/dev/null .venv-lock/bin/pip-compile --upgrade --quiet --generate-hashes \
	  --allow-unsafe --strip-extras --no-emit-index-url --no-emit-find-links \
	  --output-file requirements/tools.txt requirements/tools.in
	rm -rf .venv-lock

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --out docs/benchmarks.md

results: $(STAMP)
	$(BIN)/python -m benchmarks.paper_table
	$(BIN)/python -m benchmarks.offices out/offices --table
	$(BIN)/python -m benchmarks.sim_table
	$(BIN)/python -m benchmarks.start_table
	$(BIN)/python -m benchmarks.robust_table
	$(BIN)/python -m benchmarks.clock_table
	$(BIN)/python -m benchmarks.clock_table --many
	$(BIN)/python -m benchmarks.clock_bound
	$(BIN)/python -m benchmarks.outofbox_table
	$(BIN)/python -m benchmarks.outofbox_table --grid
	$(BIN)/python -m benchmarks.fuzz_inputs

figures: $(STAMP)
	$(BIN)/python -m benchmarks.sim_table --figures
	$(BIN)/blindloc render maps/willow-garage/map.yaml --dpi 250 -q -o docs/figures/willow-garage.png
	@mkdir -p out
	$(BIN)/blindloc plan maps/willow-garage/map.yaml -q -o out/willow-garage-plan.json || test $$? -eq 3
	$(BIN)/blindloc render maps/willow-garage/map.yaml --plan out/willow-garage-plan.json --stages 0,5,15 --dpi 100 -q -o docs/figures/willow-garage-plan.png

clean:
	rm -rf $(VENV) .venv-latest .venv-oldest .venv-lock .pytest_cache .mypy_cache \
	  .ruff_cache .hypothesis dist
