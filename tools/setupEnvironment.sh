#!/usr/bin/env bash
# Creates the project's virtual environment with pinned dependencies and checks that VTK imports.
# Called by `make venv` (and so by `make demo` and `make test`).
set -euo pipefail
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  echo "error: $PYTHON not found; install Python 3.10 to 3.12 or run make PYTHON=python3.12" >&2
  exit 1
fi
version=$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
case "$version" in
  3.10|3.11|3.12) ;;
  *) echo "error: $PYTHON is Python $version; CurvedSections needs Python 3.10 to 3.12 (slicer-core wheels)." \
          "Run e.g. make PYTHON=python3.12" >&2; exit 1 ;;
esac

if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --upgrade pip
"$VENV/bin/python" -m pip install --quiet -r requirements.txt
"$VENV/bin/python" -m pip install --quiet --no-deps -e .

# VTK's rendering libraries need libGL and libXrender on a bare Linux machine.
if ! "$VENV/bin/python" -c "import vtk" >/dev/null 2>&1; then
  echo "VTK does not import: system libraries for OpenGL are missing." >&2
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "Installing libgl1 libxrender1 libegl1 with apt-get ..." >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libgl1 libxrender1 libegl1 libosmesa6 >/dev/null
  else
    echo "Install them (Debian/Ubuntu: sudo apt-get install libgl1 libxrender1 libegl1) and run make again." >&2
    exit 1
  fi
  "$VENV/bin/python" -c "import vtk" || { echo "error: VTK still does not import" >&2; exit 1; }
fi

# The compiled kernels (numba): compiled once here into their per-user cache (CurvedSectionsLib/Warmup.py,
# README "First use"), so that the first sections of a new process load them instead of waiting for the compiler.
# Never fails the set-up: without numba, or where the warm-up fails, the kernels compile on first use or numpy serves.
if "$VENV/bin/python" -c "import numba" >/dev/null 2>&1; then
  echo "Compiling the kernels into their cache (once; about a minute on 2 cores) ..."
  "$VENV/bin/curved-sections" warmup || echo "warning: the kernels' warm-up failed; they compile on their first use" >&2
else
  echo "numba is not installed: no kernels to compile, the numpy paths are used."
fi
echo "Environment ready in $VENV (Python $version)."
