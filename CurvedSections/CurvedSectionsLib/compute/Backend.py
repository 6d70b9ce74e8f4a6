"""The one place that chooses between the compiled kernels (numba) and the numpy paths.

Every fast algorithm has two implementations: a plain numpy one, and a numba kernel module of this package
(SamplingKernels, SurfaceKernels, DistortionKernels, FlatteningKernels) that computes the same thing in compiled
loops. Callers ask kernels(name) for the kernel module and take their numpy path where it returns None:

- numba is not part of Slicer: without it (or where it does not load) every algorithm runs on numpy;
- the environment variable CURVED_SECTIONS_COMPILED=0 (or false, no, off) turns the kernels off for the process;
- setCompiled(False), or `with compiledKernels(False):`, turns them off from Python (tests, benchmarks), and
  setCompiled(True) back on (where numba loads); setCompiled(None) returns to the environment variable's choice.

numba is imported on the first request, not at import time; each kernel is compiled on its first use for each
array type (about a second) and its machine code cached on disk, so that a new process loads it in milliseconds:

- the cache folder is NUMBA_CACHE_DIR where the user set it; otherwise the one given to setCacheDir (the Slicer
  module gives one in Slicer's cache folder), else defaultCacheDir() (per user: ~/.cache/curved-sections/numba on
  Linux, ~/Library/Caches/curved-sections/numba on macOS, %LOCALAPPDATA%\\curved-sections\\numba on Windows), set
  as NUMBA_CACHE_DIR before numba is imported (so batch workers inherit it). Numba's default, __pycache__ next
  to the kernel modules, may be read-only in an installed extension. numba keys its cache by the source file's
  path and time stamp and by the argument types;
- the warm-up (CurvedSectionsLib/Warmup.py, `curved-sections warmup`, run by tools/setupEnvironment.sh) fills
  the cache with every signature the library uses; warmUpInBackground(work) runs such a warm-up in a thread of
  its own while kernels() gives the numpy paths to every other thread, so nothing waits for the compiler (the
  Slicer module and the web page start it).

The kernels and the numpy paths compute the same quantities but not with the same rounding (the kernels keep
values in registers and order their sums their own way): the tests compare them to a stated tolerance (about 1e-9
relative, see Testing/), not bit for bit.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import sys
import threading

ENVIRONMENT_VARIABLE = "CURVED_SECTIONS_COMPILED"
CACHE_DIR_VARIABLE = "NUMBA_CACHE_DIR"
KERNEL_MODULES = ("SamplingKernels", "SurfaceKernels", "DistortionKernels", "FlatteningKernels")
WARM_UP_THREAD_NAME = "CurvedSectionsWarmUp"  # a side thread (Threads.SIDE_THREAD_PREFIXES): its work stays in it

_lock = threading.Lock()
_numbaChecked = False
_unavailableReason = None  # why the kernels cannot be used here (numba missing, disabled), or None
_modules = {}  # kernel module name: the module, once imported
_failedModules = set()
_override = None  # setCompiled's choice: True, False, or None (the environment variable's)
_requestedCacheDir = None  # setCacheDir's folder
_cacheDir = None  # the folder numba caches the kernels in, once numba is imported (None: numba's own choice)
_warmUpThread = None  # the background warm-up's thread while it runs (then kernels() serves only that thread)
_threadState = threading.local()  # warmingUp: True in the warm-up's thread


def _environmentAllows() -> bool:
    return os.environ.get(ENVIRONMENT_VARIABLE, "1").strip().lower() not in ("0", "false", "no", "off")


def defaultCacheDir() -> str:
    """The per-user folder of the compiled kernels' cache: curved-sections/numba in the platform's cache folder
    ($XDG_CACHE_HOME or ~/.cache on Linux, ~/Library/Caches on macOS, %LOCALAPPDATA% on Windows)."""
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.join(os.path.expanduser("~"), "AppData", "Local")
    elif sys.platform == "darwin":
        base = os.path.join(os.path.expanduser("~"), "Library", "Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "curved-sections", "numba")


def setCacheDir(folder: str | None) -> bool:
    """Where the compiled kernels are cached (None: defaultCacheDir()), unless NUMBA_CACHE_DIR is set. Takes effect
    where numba is not imported yet by the kernels (returns False otherwise, and changes nothing): the Slicer module
    calls it in its setup, before the warm-up."""
    global _requestedCacheDir
    with _lock:
        if _numbaChecked:
            if folder is not None and os.path.abspath(folder) != _cacheDir:
                logging.warning("CurvedSections: the kernels' cache folder is already %s; %s is not used", _cacheDir,
                                folder)
            return False
        _requestedCacheDir = None if folder is None else os.path.abspath(folder)
        return True


def cacheDir() -> str | None:
    """The folder numba caches the kernels in (after their first request; None before, or where no folder could
    be made: then numba's own choice, __pycache__ beside the kernel modules or its user-wide cache)."""
    _checkNumba()
    return _cacheDir


def _chooseCacheDir() -> None:
    """Sets NUMBA_CACHE_DIR (where the user did not) to a writable folder, before numba is imported."""
    global _cacheDir
    folder = os.environ.get(CACHE_DIR_VARIABLE) or _requestedCacheDir or defaultCacheDir()
    try:
        os.makedirs(folder, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise PermissionError(f"{folder} is not writable")
    except OSError as error:
        logging.warning("CurvedSections: no cache folder for the compiled kernels (%s); numba chooses one", error)
        return
    _cacheDir = os.path.abspath(folder)
    os.environ[CACHE_DIR_VARIABLE] = _cacheDir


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
        _chooseCacheDir()
        try:
            importedBefore = "numba" in sys.modules
            import numba
            if importedBefore and _cacheDir is not None and numba.config.CACHE_DIR != _cacheDir:
                numba.core.config.reload_config()  # numba read its environment before the folder was set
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
    are off (setCompiled, CURVED_SECTIONS_COMPILED) or unavailable (no numba, or the module does not import), or
    a background warm-up runs and the caller is not its thread (warmUpInBackground)."""
    if not compiledEnabled():
        return None
    if _warmUpThread is not None and not getattr(_threadState, "warmingUp", False):
        return None  # the warm-up compiles: the numpy paths serve the other threads meanwhile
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


def warmUpInBackground(work, onDone=None) -> threading.Thread | None:
    """Runs work() (the warm-up: Warmup.warmUp, tiny sections through every kernel signature) in a daemon thread
    named WARM_UP_THREAD_NAME, where kernels() gives the kernel modules; until it ends, kernels() gives None in
    every other thread, so their sections take the numpy paths and never wait for the compiler. Then onDone(error)
    (error: None, or the exception work raised: logged, the kernels still switched on). The switch goes one way
    only, from None to the modules, where each caller asks kernels() once per step: a section that started on the
    numpy paths may end on the kernels, both computing the same values to their tolerance.

    Returns the thread (the running one where a warm-up runs already), or None where there is nothing to
    compile: the kernels are off or unavailable (then onDone is not called)."""
    global _warmUpThread
    if not compiledEnabled():
        return None
    with _lock:
        if _warmUpThread is not None:
            return _warmUpThread

        def run():
            global _warmUpThread
            _threadState.warmingUp = True
            error = None
            try:
                work()
            except Exception as exception:  # the kernels then compile on their first use, as without a warm-up
                error = exception
                logging.warning("CurvedSections: the kernels' warm-up failed (%s: %s)", type(error).__name__, error)
            finally:
                _threadState.warmingUp = False
                _warmUpThread = None
            if onDone is not None:
                onDone(error)
        _warmUpThread = threading.Thread(target=run, name=WARM_UP_THREAD_NAME, daemon=True)
        thread = _warmUpThread
    thread.start()
    return thread


def warmingUp() -> bool:
    """Whether a background warm-up runs (kernels() then gives None outside its thread)."""
    return _warmUpThread is not None


def waitForWarmUp(timeout: float | None = None) -> bool:
    """Waits for the background warm-up, if one runs; whether none runs any more."""
    thread = _warmUpThread
    if thread is not None:
        thread.join(timeout)
    return _warmUpThread is None
