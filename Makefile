# Both targets create (or refresh, when pyproject.toml changed) the virtual environment first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fidelity demo --out out
	$(VENV)/bin/fidelity simulate --device "Adreno (TM) 540" --governor talk --plot out/adreno-540-talk.png
	$(VENV)/bin/fidelity simulate --device adreno-540 --governor fidelity --plot out/adreno-540-fidelity.png

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest -q

bench: $(STAMP)
	$(PY) bench/fleet_throughput.py
	$(PY) bench/governors.py
	$(PY) bench/service_load.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
