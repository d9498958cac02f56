# Two commands: `make demo` runs the main job, `make test` runs the tests.
# Each creates .venv and installs everything it needs on first use.
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint install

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

# the loop between two edits: unit and property tests of every room, no end-to-end episodes
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m "not slow"
