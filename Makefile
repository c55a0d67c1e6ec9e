# Set-up and checks. `make demo` and `make test` are the only two commands a newcomer needs.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
AMS := $(VENV)/bin/ams
PIP := $(PY) -m pip --disable-pip-version-check -q

.PHONY: setup dev robot browser demo test test-fast lint typecheck clean

# Build .venv with the project (torch first: the CPU build 2.13.0 that pip finds on this disk).
setup: $(VENV)/.setup-done

$(VENV)/.setup-done: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install torch==2.13.0
	$(PIP) install -e .
	$(AMS) fetch
	touch $@

dev: $(VENV)/.dev-done

$(VENV)/.dev-done: $(VENV)/.setup-done
	$(PIP) install -e '.[dev]'
	$(AMS) robot setup
	touch $@

# The real-G1 bridge's CycloneDDS 0.10.2 (Debian's libraries into the cache, the binding
# built against them; no root). `make test` does it too: the bridge's tests need it.
robot: setup
	$(AMS) robot setup

# Debian's Chromium for the viewer's browser test (Playwright drives it; its own browser
# download does not work offline). Needs root or sudo for apt-get.
browser:
	@command -v chromium >/dev/null || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends chromium; }

demo: setup
	$(AMS) demo --out demo

lint: dev
	$(VENV)/bin/ruff check src tests

typecheck: dev
	$(VENV)/bin/mypy

test: dev browser lint typecheck
	$(VENV)/bin/pytest

# The inner loop: everything but the tests marked slow (about two minutes on two cores).
test-fast: dev lint
	$(VENV)/bin/pytest -m "not slow"

clean:
	rm -rf $(VENV) demo .pytest_cache .ruff_cache .mypy_cache
