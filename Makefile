# The two commands of the README: `make demo` and `make test`. Each does its own set-up.
.PHONY: setup demo test golden bench tradeoff-docs clean

VENV := .venv
DEMDECK := $(VENV)/bin/demdeck
# pytest workers: the machine's cores (engine runs are single-threaded processes)
JOBS ?= $(shell nproc 2>/dev/null || echo 2)

setup:
	@bash scripts/setup.sh

demo: setup
	@$(VENV)/bin/python scripts/demo_prediction.py
	$(DEMDECK) doctor
	$(DEMDECK) estimate studies/proppant_compression.toml
	$(DEMDECK) run studies/proppant_compression.toml --engine liggghts --out runs/proppant_compression --overwrite
	$(DEMDECK) sweep studies/proppant_sweep.toml --out runs/proppant_sweep --dry-run
	$(DEMDECK) sweep studies/proppant_sweep.toml --out runs/proppant_sweep
	$(DEMDECK) report runs/proppant_sweep

test: setup
	$(VENV)/bin/python -m pytest -n $(JOBS) -q -p no:cacheprovider

golden: setup
	$(VENV)/bin/python scripts/regen_golden.py

bench: setup
	$(VENV)/bin/python -m bench

# docs/tradeoff.md, its tables and figures, re-measured (about 11-14 minutes; run it on an idle machine)
tradeoff-docs: setup
	$(VENV)/bin/python scripts/make_tradeoff_docs.py

clean:
	rm -rf runs .pytest_cache
