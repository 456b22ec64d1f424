# Two commands on a fresh machine with Python 3 and make:
#   make demo   install into .venv and run the main demo
#   make test   install into .venv (with test extras), lint, type-check, build the docs and
#               run the suite
#   make docs   build the documentation site into site/ (mkdocs, strict)
# Installs take the tested versions from constraints.txt; `make lock` refreshes that file
# (the newest versions pyproject.toml allows, from a fresh venv) and `make test` then
# tells whether they still pass.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
LOCK_VENV ?= /tmp/prrs-lock-venv

.PHONY: demo test lint docs bench clean lock

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	$(BIN)/python -m planner.warm_up  # numba compiles here once, not in the first service
	touch $@

# Rebuild constraints.txt: every package a fresh install of '.[dev]' brings, pinned for the
# Python that made it (another Python installs unpinned: run `make lock` with it).
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LOCK_VENV)/bin/python -m pip install --quiet -e '.[dev]'
	py=$$($(LOCK_VENV)/bin/python -c 'import sys; print("%d.%d" % sys.version_info[:2])'); \
	{ echo "# Tested versions: make installs with pip -c constraints.txt. Made by 'make lock'"; \
	  echo "# (a fresh venv, Python $$py, $$(uname -m)); edit pyproject.toml, not this."; \
	  $(LOCK_VENV)/bin/python -m pip freeze --exclude-editable \
	    | sed "s/\$$/; python_version == \"$$py\"/"; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
	rm -rf $(LOCK_VENV)

demo: $(VENV)/.installed
	$(BIN)/prrs demo

test: $(VENV)/.installed
	$(BIN)/ruff check control planner service tests benchmarks scripts
	$(BIN)/mypy
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet
	$(BIN)/python -m pytest

lint: $(VENV)/.installed
	$(BIN)/ruff check control planner service tests benchmarks scripts
	$(BIN)/ruff format --check control planner service tests benchmarks scripts
	$(BIN)/mypy

# The documentation site (mkdocs.yml, pages in docs/): broken links and references fail it.
docs: $(VENV)/.installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.bench_kinematics

clean:
	rm -rf $(VENV) $(LOCK_VENV) *.egg-info site .pytest_cache .mypy_cache .ruff_cache .hypothesis
