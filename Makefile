# The README's two commands: `make demo` and `make test`. Both set everything up themselves.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.nyud-installed
DEMO_DIR ?= demo-output

.PHONY: demo test bench lint setup clean

$(STAMP): pyproject.toml setup.py scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	NYUD_DEMO_DIR=$(DEMO_DIR) bash demo/run.sh

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m pytest -q -s bench --benchmark-only --benchmark-columns=min,median,mean,max,rounds -p no:cacheprovider

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	chmod -R u+w $(DEMO_DIR) 2>/dev/null || true
	rm -rf $(DEMO_DIR) build dist *.egg-info
