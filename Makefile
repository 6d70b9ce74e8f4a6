# Two entry points for newcomers and CI (see README): `make demo` and `make test`.
# Each creates the virtual environment .venv in the checkout with pinned dependencies.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_OUT ?= demo-output

.PHONY: demo test bench venv clean web web-install

venv: $(VENV)/.installed

$(VENV)/.installed: requirements.txt pyproject.toml tools/setupEnvironment.sh
	PYTHON=$(PYTHON) VENV=$(VENV) bash tools/setupEnvironment.sh
	touch $@

demo: venv
	$(BIN)/curved-sections demo --out $(DEMO_OUT)

test: venv
	$(BIN)/python -m pytest Testing $(PYTEST_ARGS)

# Benchmarks print figures (no pass/fail). libigl is installed for the flattening comparison only.
# tools/compareVmtkCenterline.py first: it makes .vmtk-venv, where the benchmarks below find vmtk (or VMTK_PYTHON).
# tools/benchmark.py: the interactive ruled-section update and its sampling beside scipy, VTK and vmtk's curved MPR
# (cubic, per output pixel), and the free-form update (tools/benchmarkFreeform.py); tools/benchmarkCrossSections.py:
# the straightened volume (61 x 61 planes along a 500 mm curve from a 512^3 volume) beside vtkImageReslice,
# vtkProbeFilter and vmtk's curved MPR; tools/benchmarkCenterline.py: the centerline of a 512^3 mask;
# tools/benchmarkFirstUse.py: the first ruled and free-form sections of a new process after the set-up's warm-up,
# and the main thread beside a background warm-up.
bench: venv
	@echo "vmtk: our centerline of the real aorta mask beside vmtk's (creates .vmtk-venv, Python 3.12, once; skipped"
	@echo "where it cannot):"
	$(BIN)/python tools/compareVmtkCenterline.py
	$(BIN)/python tools/benchmark.py $(BENCH_ARGS)
	$(BIN)/python -m pip install --quiet libigl==2.6.3
	$(BIN)/python tools/benchmarkFlattening.py
	$(BIN)/python tools/benchmarkCenterline.py
	$(BIN)/python tools/benchmarkCrossSections.py
	$(BIN)/python tools/benchmarkFirstUse.py
	@echo "Web: latency from a moved control point to the updated flattened image, and from a window/level drag to every"
	@echo "view, in the page (needs make web-install, chromium and playwright-core; skipped otherwise):"
	-$(BIN)/python -m pytest Testing/test_Web.py -q -s -p no:cacheprovider \
	  -k "test_dragging_a_point_updates_the_section_within_a_fraction_of_a_second or \
	  test_window_level_drag_latency_to_every_view" 2>&1 | grep -E "drag:|drag latency|skipped|passed|failed"

# The browser front end: installs the optional extra `web` (trame-slicer) into the venv, then serves the
# phantom (or WEB_ARGS, e.g. WEB_ARGS="--volume ct.nrrd --port 8080") on http://127.0.0.1:8080/.
web: web-install
	$(BIN)/curved-sections web $(WEB_ARGS)

web-install: $(VENV)/.web-installed

$(VENV)/.web-installed: $(VENV)/.installed pyproject.toml
	$(BIN)/python -m pip install --quiet -r requirements.txt -e '.[web]'  # the pins hold beside the extra
	touch $@

clean:
	rm -rf $(VENV) $(DEMO_OUT)
