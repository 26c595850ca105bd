# talkinghead: `make install` sets up everything (system packages, .venv, the package); `make test` runs the suite.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
SYSTEM_PACKAGES := espeak-ng chromium

.PHONY: install system-deps venv test test-all lint bench clean

install: system-deps venv

# Debian packages: espeak-ng (second TTS engine), chromium (browser tests, driven by Playwright). Installed with apt-get when we are root;
# otherwise say what is missing.
system-deps:
	@missing=""; for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "please install these Debian packages (as root): apt-get install$$missing" >&2; \
	  fi; \
	fi

# The last step compiles the package: an editable install compiles nothing, and with PYTHONDONTWRITEBYTECODE
# set every run would compile it again (a fifth of a second of each `say`).
venv:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	$(BIN)/python -m compileall -q src >/dev/null

test:
	$(BIN)/python -m pytest -q -m "not slow"

test-all:
	$(BIN)/python -m pytest -q

lint:
	$(BIN)/ruff check src tests benchmarks

bench:
	$(BIN)/python benchmarks/align_grid.py
	$(BIN)/python benchmarks/align_vidtimit.py
	$(BIN)/python benchmarks/tts_roundtrip.py

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .ruff_cache
