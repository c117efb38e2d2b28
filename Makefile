# Both targets create (or refresh, when pyproject.toml or the lock file changed) the virtual
# environment first, from requirements.lock: every Python dependency pinned with its hashes.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
LOCK := requirements.lock
RUNTIME_LOCK := requirements-runtime.lock
# `make lock` resolves with this uv, in a throw-away environment of its own
LOCK_TOOL := .lock-tool
UV_VERSION := 0.13.15
UV_COMPILE := $(LOCK_TOOL)/bin/uv pip compile --universal --python-version 3.11 --generate-hashes \
	--custom-compile-command "make lock" $(if $(UPGRADE),--upgrade)

# Debian packages: headless EGL + Mesa (the renderer), glslang + SPIRV-Tools (shader statistics),
# Chromium (the dashboard pages' browser tests and screenshots, driven by Playwright); installed
# when missing
SYSTEM_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri glslang-tools spirv-tools chromium

.PHONY: demo test bench docs clean system-deps lock

system-deps:
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing $$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-upgrade $$missing; \
	fi

$(STAMP): pyproject.toml $(LOCK) | system-deps
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# Refresh the lock files after a change to the dependencies in pyproject.toml: `make lock` keeps
# every pin that still fits and resolves only what changed; `make lock UPGRADE=1` moves every
# package to its newest release. Both files cover every platform and Python >= 3.11; the runtime
# one (the Docker image) is the same pins less the dev tools. Then `make test`, and commit both.
lock:
	python3 -m venv $(LOCK_TOOL)
	$(LOCK_TOOL)/bin/python -m pip install --quiet uv==$(UV_VERSION)
	python3 -c 'import tomllib; print(*tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"], sep="\n")' \
		> $(LOCK_TOOL)/build-system.in
	$(UV_COMPILE) pyproject.toml $(LOCK_TOOL)/build-system.in --extra dev -o $(LOCK)
	$(UV_COMPILE) pyproject.toml $(LOCK_TOOL)/build-system.in -c $(LOCK) -o $(RUNTIME_LOCK)

demo: $(STAMP)
	$(VENV)/bin/fidelity demo --out out
	$(VENV)/bin/fidelity dashboard screenshot --database-url sqlite:///out/demo.sqlite3 --out out
	$(VENV)/bin/fidelity simulate --device "Adreno (TM) 540" --governor talk --plot out/adreno-540-talk.png
	$(VENV)/bin/fidelity simulate --device adreno-540 --governor fidelity --plot out/adreno-540-fidelity.png
	$(VENV)/bin/fidelity render --contact-sheet out/tiers.png --size 480x270
	$(VENV)/bin/fidelity render --tier ultra --size 1280x720 --out out/arena-ultra.png
	$(VENV)/bin/fidelity vfx compare --out out/vfx-compare.png

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest -q

# the docs site (mkdocs.yml) into out/site; the CLI and API references and the Measured page are
# generated as it builds (fidelity/docs_hooks.py); --strict: a broken link or anchor fails it
docs: $(STAMP)
	$(VENV)/bin/mkdocs build --strict

# every bench (bench/run_all.py: each runs to its end whatever the others did), then the table of every
# target's verdict; exits 1 when a target was missed. JSON of each run in out/bench
bench: $(STAMP)
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV) $(LOCK_TOOL) out .pytest_cache .ruff_cache
