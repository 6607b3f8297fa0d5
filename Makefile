# blindloc: `make demo` runs the main job on a shipped map, `make test` passes the tests.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench results figures lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# pip's and setuptools' chatter goes to a log, shown only when the install fails.
$(STAMP): pyproject.toml | $(BIN)/python
	@echo "installing blindloc and its dependencies into $(VENV) (log: $(VENV)/install.log)"
	@$(BIN)/python -m pip install -e '.[dev]' > $(VENV)/install.log 2>&1 || \
	  { cat $(VENV)/install.log; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	@mkdir -p out
	$(BIN)/blindloc plan maps/lab.yaml -o out/lab-plan.json
	@$(BIN)/python -c "import json; p = json.load(open('out/lab-plan.json')); r = p['result']; \
	  print('plan: %d stages; then the robot is within %.2f m of (%.3f, %.3f) with probability %.3f' \
	  % (len(p['steps']), p['model']['epsilon'], *r['point'], r['probability'])); \
	  print('headings:', ', '.join('%.3f' % s['heading'] for s in p['steps']))"
	$(BIN)/blindloc simulate out/lab-plan.json --map maps/lab.yaml --trials 10000
	$(BIN)/blindloc render maps/lab.yaml --plan out/lab-plan.json --trajectories 4 -o out/lab-plan.png
	@echo "figure: out/lab-plan.png (the belief along the walls, stage by stage)"

lint: $(STAMP)
	$(BIN)/ruff check blindloc tests benchmarks
	$(BIN)/mypy blindloc
	$(BIN)/lint-imports

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --out docs/benchmarks.md

results: $(STAMP)
	$(BIN)/python -m benchmarks.paper_table
	$(BIN)/python -m benchmarks.sim_table
	$(BIN)/python -m benchmarks.start_table
	$(BIN)/python -m benchmarks.robust_table
	$(BIN)/python -m benchmarks.clock_table
	$(BIN)/python -m benchmarks.clock_bound

figures: $(STAMP)
	$(BIN)/python -m benchmarks.sim_table --figures
	$(BIN)/blindloc render maps/willow-garage/map.yaml --dpi 250 -q -o docs/figures/willow-garage.png
	@mkdir -p out
	$(BIN)/blindloc plan maps/willow-garage/map.yaml -q -o out/willow-garage-plan.json || test $$? -eq 3
	$(BIN)/blindloc render maps/willow-garage/map.yaml --plan out/willow-garage-plan.json --stages 0,5,15 --dpi 100 -q -o docs/figures/willow-garage-plan.png

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
