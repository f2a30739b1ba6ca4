# The README's two commands: `make demo` and `make test`. Both set everything up themselves.
VENV   := .venv
PY     := $(VENV)/bin/python
# nyud and what the demo runs; then the test, benchmark and lint tools (the "dev" extra)
STAMP     := $(VENV)/.nyud-installed
DEV_STAMP := $(VENV)/.nyud-dev-installed
SETUP_INPUTS := pyproject.toml setup.py scripts/setup.sh
DEMO_DIR ?= demo-output

.PHONY: demo test bench lint setup setup-dev clean

$(STAMP): $(SETUP_INPUTS)
	bash scripts/setup.sh demo
	touch $(STAMP)

# one pass on a fresh clone; after `make demo`, only the dev tools are added
$(DEV_STAMP): $(SETUP_INPUTS)
	bash scripts/setup.sh dev
	touch $(STAMP) $(DEV_STAMP)

setup: $(STAMP)

setup-dev: $(DEV_STAMP)

demo: $(STAMP)
	NYUD_DEMO_DIR=$(DEMO_DIR) bash demo/run.sh

test: $(DEV_STAMP)
	$(PY) -m pytest -q

bench: $(DEV_STAMP)
	$(PY) -m pytest -q -s bench --benchmark-only --benchmark-columns=min,median,mean,max,rounds -p no:cacheprovider

lint: $(DEV_STAMP)
	$(VENV)/bin/ruff check .

clean:
	chmod -R u+w $(DEMO_DIR) 2>/dev/null || true
	rm -rf $(DEMO_DIR) build dist *.egg-info
