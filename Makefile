# Two commands: `make demo` runs the main job, `make test` runs the tests.
# Both create .venv (make install) when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast bench clean

install: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e '.[all,test,dev]'
	touch $(STAMP)

# Everything but the untuned-platform family's closed-loop runs.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not family"

demo: $(STAMP)
	$(BIN)/pnmpc simulate increasing-speed --out runs/demo

# Two workers (the machine's cores); a platform's family runs stay on one worker (xdist_group).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

bench: $(STAMP)
	$(BIN)/pnmpc bench --json runs/bench.json

clean:
	rm -rf $(VENV) runs .pytest_cache
