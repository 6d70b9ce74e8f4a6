"""The one place that chooses between the compiled kernels (numba) and the numpy paths.

Every fast algorithm has two implementations: a plain numpy one, and a numba kernel module of this package
(SamplingKernels, SurfaceKernels, DistortionKernels, FlatteningKernels) that computes the same thing in compiled
loops. Callers ask kernels(name) for the kernel module and take their numpy path where it returns None:

- numba is not part of Slicer: without it (or where it does not load) every algorithm runs on numpy;
- the environment variable CURVED_SECTIONS_COMPILED=0 (or false, no, off) turns the kernels off for the process;
- setCompiled(False), or `with compiledKernels(False):`, turns them off from Python (tests, benchmarks), and
  setCompiled(True) back on (where numba loads); setCompiled(None) returns to the environment variable's choice.

numba is imported on the first request, not at import time; each kernel is compiled on its first use for each
array type (about a second) and cached on disk next to its module or in numba's user cache.

The kernels and the numpy paths compute the same quantities but not with the same rounding (the kernels keep
values in registers and order their sums their own way): the tests compare them to a stated tolerance (about 1e-9
relative, see Testing/), not bit for bit.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import threading

ENVIRONMENT_VARIABLE = "CURVED_SECTIONS_COMPILED"
KERNEL_MODULES = ("SamplingKernels", "SurfaceKernels", "DistortionKernels", "FlatteningKernels")

_lock = threading.Lock()
_numbaChecked = False
_unavailableReason = None  # why the kernels cannot be used here (numba missing, disabled), or None
_modules = {}  # kernel module name: the module, once imported
_failedModules = set()
_override = None  # setCompiled's choice: True, False, or None (the environment variable's)


def _environmentAllows() -> bool:
    return os.environ.get(ENVIRONMENT_VARIABLE, "1").strip().lower() not in ("0", "false", "no", "off")


def _checkNumba() -> str | None:
    """Imports numba once; returns why the kernels are unavailable, or None."""
    global _numbaChecked, _unavailableReason
    with _lock:
        if _numbaChecked:
            return _unavailableReason
        _numbaChecked = True
        if not _environmentAllows():
            _unavailableReason = f"disabled by {ENVIRONMENT_VARIABLE}"
            return _unavailableReason
        try:
            import numba  # noqa: F401
        except ImportError as error:
            _unavailableReason = f"numba cannot be imported ({error})"
            logging.debug("CurvedSections: %s; the numpy paths are used", _unavailableReason)
        except Exception as error:  # an installed numba that does not work here (e.g. a numpy it does not support)
            _unavailableReason = f"numba does not load ({type(error).__name__}: {error})"
            logging.warning("CurvedSections: %s; the numpy paths are used", _unavailableReason)
        return _unavailableReason


def available() -> bool:
    """Whether the compiled kernels can be used in this process (numba loads, the environment allows them),
    whatever setCompiled chose."""
    return _checkNumba() is None


def unavailableReason() -> str | None:
    """Why the compiled kernels cannot be used here, or None where they can."""
    return _checkNumba()


def setCompiled(enabled: bool | None) -> None:
    """Turns the compiled kernels on (True: where available) or off (False) for every algorithm; None returns to
    the default (on, unless CURVED_SECTIONS_COMPILED turns them off)."""
    global _override
    _override = None if enabled is None else bool(enabled)


def compiledEnabled() -> bool:
    """Whether kernels() gives kernel modules now: available, and not turned off by setCompiled(False)."""
    return _override is not False and available()


@contextlib.contextmanager
def compiledKernels(enabled: bool):
    """Within the block, the compiled kernels on (where available) or off; the former choice afterwards."""
    previous = _override
    setCompiled(enabled)
    try:
        yield
    finally:
        setCompiled(previous)


def kernels(name: str):
    """The kernel module name (one of KERNEL_MODULES), imported once, or None for the numpy path: the kernels
    are off (setCompiled, CURVED_SECTIONS_COMPILED) or unavailable (no numba, or the module does not import)."""
    if not compiledEnabled():
        return None
    module = _modules.get(name)
    if module is not None:
        return module
    if name not in KERNEL_MODULES:
        raise ValueError(f"unknown kernel module {name!r}: one of {', '.join(KERNEL_MODULES)}")
    if name in _failedModules:
        return None
    try:
        module = importlib.import_module(f".{name}", __package__)
    except Exception as error:  # ImportError, or numba failing on a kernel's definition
        logging.warning("CurvedSections: %s cannot be imported (%s: %s); its numpy path is used", name,
                        type(error).__name__, error)
        _failedModules.add(name)
        return None
    _modules[name] = module
    return module


def samplingKernels():
    """SamplingKernels (nearest and linear sampling), or None."""
    return kernels("SamplingKernels")


def surfaceKernels():
    """SurfaceKernels (the Coons mesh grid and fold check, the ruled grid and mesh, the flattening's iso-curve
    steps), or None."""
    return kernels("SurfaceKernels")


def distortionKernels():
    """DistortionKernels (the distortion map and its summary values), or None."""
    return kernels("DistortionKernels")


def flatteningKernels():
    """FlatteningKernels (the flattening's cut search, cut points and raster), or None."""
    return kernels("FlatteningKernels")
