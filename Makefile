# Two commands: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv (make install) when it is missing.
# `make lint` checks style and types (ruff, mypy; configured in pyproject.toml),
# `make format` applies ruff's fixes and format, `make docs` builds the site into site/.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast bench lint format docs clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e '.[all,test,dev]'
	touch $(STAMP)

# The quick subset: no family runs, no module marked slow (tests/conftest.py).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not family and not slow"

demo: $(STAMP)
	$(BIN)/pnmpc simulate increasing-speed --out runs/demo

# Two workers (the machine's cores); a platform's family runs stay on one worker (xdist_group).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=10

bench: $(STAMP)
	$(BIN)/pnmpc bench --json runs/bench.json

# All three run, so one report shows every finding; the target fails if any did.
lint: $(STAMP)
	@status=0; \
	$(BIN)/ruff check . || status=1; \
	$(BIN)/ruff format --check . || status=1; \
	$(BIN)/mypy || status=1; \
	exit $$status

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

docs: $(STAMP)
	$(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) runs .pytest_cache site
