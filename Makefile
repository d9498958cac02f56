# Two commands: `make demo` runs the main job, `make test` runs the tests.
# Each creates .venv and installs everything it needs on first use.
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast results lint install

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/scenesense-explore demo --out runs/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/python -m pytest -q

# every figure the README cites, rerun into runs/results and checked against the committed
# ones (resumes; see experiments/published.toml)
results: $(STAMP)
	$(VENV)/bin/scenesense-explore reproduce --out runs/results

# the loop between two edits: unit and property tests of every room, no end-to-end episodes
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m "not slow"
