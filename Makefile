# Both targets create (or refresh, when pyproject.toml changed) the virtual environment first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

# Debian packages: headless EGL + Mesa (the renderer), glslang + SPIRV-Tools (shader statistics);
# installed when missing
SYSTEM_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri glslang-tools spirv-tools

.PHONY: demo test bench clean system-deps

system-deps:
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing $$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-upgrade $$missing; \
	fi

$(STAMP): pyproject.toml | system-deps
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fidelity demo --out out
	$(VENV)/bin/fidelity simulate --device "Adreno (TM) 540" --governor talk --plot out/adreno-540-talk.png
	$(VENV)/bin/fidelity simulate --device adreno-540 --governor fidelity --plot out/adreno-540-fidelity.png
	$(VENV)/bin/fidelity render --contact-sheet out/tiers.png --size 480x270
	$(VENV)/bin/fidelity render --tier ultra --size 1280x720 --out out/arena-ultra.png
	$(VENV)/bin/fidelity vfx compare --out out/vfx-compare.png

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest -q

bench: $(STAMP)
	$(PY) bench/render_tiers.py
	$(PY) bench/light_culling.py
	$(PY) bench/skinning.py
	$(PY) bench/fleet_throughput.py
	$(PY) bench/governors.py
	$(PY) bench/service_load.py
	$(PY) bench/analytics_scale.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
