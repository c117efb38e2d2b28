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
	$(VENV)/bin/fidelity simulate --device "Adreno (TM) 530" --governor talk --plot out/adreno-530-talk.png
	$(VENV)/bin/fidelity simulate --device adreno-530 --governor fidelity --plot out/adreno-530-fidelity.png
	$(VENV)/bin/fidelity fleet

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/pytest -q

bench: $(STAMP)
	$(PY) bench/fleet_throughput.py
	$(PY) bench/governors.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
