# Two entry points for newcomers and CI (see README): `make demo` and `make test`.
# Each creates the virtual environment .venv in the checkout with pinned dependencies.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_OUT ?= demo-output

.PHONY: demo test bench venv clean

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt pyproject.toml tools/setupEnvironment.sh
	PYTHON=$(PYTHON) VENV=$(VENV) bash tools/setupEnvironment.sh
	touch $@

demo: venv
	$(BIN)/curved-sections demo --out $(DEMO_OUT)

test: venv
	$(BIN)/python -m pytest Testing $(PYTEST_ARGS)

# Benchmarks print figures (no pass/fail). libigl is installed for the flattening comparison only.
# tools/benchmark.py: the interactive ruled-section update and its sampling beside scipy and VTK.
bench: venv
	$(BIN)/python tools/benchmark.py $(BENCH_ARGS)
	$(BIN)/python -m pip install --quiet libigl==2.6.3
	$(BIN)/python tools/benchmarkFlattening.py

clean:
	rm -rf $(VENV) $(DEMO_OUT)
