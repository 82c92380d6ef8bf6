# The README's two commands. Each does all of its own set-up (scripts/setup.sh):
# the Vulkan driver SAPIEN needs, the virtual environment, every pinned package.
VENV ?= .venv
OUT ?= out/demo
DATA ?=
SEED ?=

.PHONY: setup demo test test-fast docs bench figures clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(VENV)/bin/edd-sim demo --out $(OUT) $(if $(DATA),--data $(DATA),) $(if $(SEED),--seed $(SEED),)

# Every test, the slow end-to-end ones (pytest -m slow: Ray clusters, the demo, killed runs) included; CI runs this.
test: setup
	$(VENV)/bin/python -m pytest -q

# The inner loop: every test but the slow end-to-end ones.
test-fast: setup
	$(VENV)/bin/python -m pytest -q -m "not slow"

# The documentation site on this machine only (127.0.0.1), rebuilt on every edit.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs serve -a 127.0.0.1:8000

bench: setup
	PY=$(VENV)/bin/python benchmarks/run_all.sh

# Which recorded figures are stale (their code changed since) and what refreshes each; the pages re-rendered.
figures: setup
	$(VENV)/bin/python scripts/figures.py status
	$(VENV)/bin/python scripts/figures.py render

clean:
	rm -rf out .pytest_cache
