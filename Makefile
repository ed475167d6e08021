# swarm-follow: `make run` flies the default swarm on the embedded simulator; `make test` runs the test suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install run test test-slow coverage lint typecheck bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip >/dev/null
	$(BIN)/python -m pip install -e '.[dev,tune]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/swarm-follow run --formation linear

# The default run on TEST_WORKERS pytest-xdist workers; each real-time group keeps to one (tests/conftest.py).
# Three on two cores: a third worker computes while the real-time tests wait.
TEST_WORKERS ?= 3

test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -n $(TEST_WORKERS) --dist loadgroup tests

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow tests

# The default run's line coverage of swarm_follow, node processes included ([tool.coverage] in pyproject.toml).
coverage: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -n $(TEST_WORKERS) --dist loadgroup --cov --cov-report=term tests

lint: $(STAMP)
	$(BIN)/ruff check swarm_follow tests
	$(BIN)/ruff format --check swarm_follow tests

typecheck: $(STAMP)
	$(BIN)/mypy swarm_follow

bench: $(STAMP)
	$(BIN)/swarm-follow bench --quick

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
