# blindloc: `make demo` runs the main job on a shipped map, `make test` passes the tests.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# pip's and setuptools' chatter goes to a log, shown only when the install fails.
$(STAMP): pyproject.toml | $(BIN)/python
	@echo "installing blindloc and its dependencies into $(VENV) (log: $(VENV)/install.log)"
	@$(BIN)/python -m pip install -e '.[dev]' > $(VENV)/install.log 2>&1 || \
	  { cat $(VENV)/install.log; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/blindloc discretize maps/lab.yaml
	$(BIN)/blindloc visibility maps/lab.yaml
	$(BIN)/blindloc track maps/lab.yaml --headings -1.5708,0,0,-1.8326,0.2618,-1.8326,0.2618

lint: $(STAMP)
	$(BIN)/ruff check blindloc tests benchmarks
	$(BIN)/mypy blindloc

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --out docs/benchmarks.md

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
