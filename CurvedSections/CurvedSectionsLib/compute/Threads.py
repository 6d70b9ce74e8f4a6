"""The library's thread pool: the threads that sampling, the surfaces' rows, the flattening's blocks and the
distortion map run on. numpy and the compiled kernels release the GIL, so these threads share the cores.
No MRML, no numba: the lowest layer, with the compiled kernels' backend (Backend).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

_threadCount = max(1, min(os.cpu_count() or 1, 4))
_executor = None
_executorLock = threading.Lock()


def threadCount() -> int:
    """Threads used by sampleArray, sampleArrayWorld and sampleRuledGrid (default: the CPU count, at most 4), but
    for calls on a side thread (onSideThread), which sample in that thread alone."""
    return _threadCount


def setThreadCount(count: int) -> None:
    """Sets the number of sampling threads (1 samples in the calling thread only)."""
    global _threadCount, _executor
    count = max(1, int(count))
    with _executorLock:
        if count != _threadCount and _executor is not None:
            _executor.shutdown(wait=False)
            _executor = None
        _threadCount = count


def pool() -> ThreadPoolExecutor:
    global _executor
    with _executorLock:
        if _executor is None:
            _executor = ThreadPoolExecutor(max_workers=_threadCount, thread_name_prefix="CurvedSectionsSampling")
        return _executor


# Threads that run beside others: the logic's mesh thread (the mesh and its texture beside the flattening) and
# the sampling threads themselves. Their chunks run in the thread itself (as CoonsSurface's rows do there). Handed
# to the sampling threads, a preview's mesh texture (66,000 points) waited for them while the flattening's threads
# held the 2 cores: 7.5 ms median beside the flattening against 2.6 ms in the mesh thread itself, for no less CPU
# time in all, its tiles in the queue ahead of any the main thread hands the sampling threads meanwhile. A sampling
# thread waiting for its own pool could also deadlock it. The kernels' background warm-up (Backend.WARM_UP_THREAD_NAME)
# is one too: its tiny sections stay in its thread, the one thread where kernels() gives the kernels meanwhile, and
# leave the pool to the sections the user asks for.
SIDE_THREAD_PREFIXES = ("CurvedSectionsMesh", "CurvedSectionsSampling", "CurvedSectionsWarmUp")


def onSideThread() -> bool:
    """Whether the calling thread is one of SIDE_THREAD_PREFIXES' (where sampling uses no other thread)."""
    return threading.current_thread().name.startswith(SIDE_THREAD_PREFIXES)


def runChunks(work, chunks) -> None:
    """work(chunk) for every chunk: on the pool's threads, or in the calling thread where one thread is set, there
    is one chunk, or the caller is a side thread."""
    if _threadCount > 1 and len(chunks) > 1 and not onSideThread():
        for _ in pool().map(work, chunks):
            pass
    else:
        for chunk in chunks:
            work(chunk)


def forRowBlocks(work, rowCount: int, columnCount: int, minimumPixels: int = 65536) -> None:
    """Calls work(firstRow, endRow) for blocks of rows covering range(rowCount), on the sampling threads
    when the grid is large enough to gain from it (numpy releases the GIL inside large operations), in the
    calling thread on a side thread (onSideThread)."""
    blocks = max(1, min(2 * _threadCount, rowCount * columnCount // max(minimumPixels, 1)))
    edges = np.linspace(0, rowCount, blocks + 1).round().astype(int)
    runChunks(lambda block: work(*block), [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a])
