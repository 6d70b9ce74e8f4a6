"""The blocks of rows or columns the flattening's steps compute at a time, and the threads they run on.

Cut points handled at a time by the numpy path's search, cut points and raster: arrays of a few hundred
kilobytes stay in the processor's caches, where numpy runs several times faster than from memory. The compiled
kernels keep their working sets small themselves: their blocks are only for the threads to share.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

from CurvedSectionsLib.compute.Threads import threadCount

BLOCK_POINTS = 1 << 17
# Points below which the blocks are computed in the calling thread: threads cost more than they save.
THREADED_POINTS = 1 << 16
# Blocks of iso-curves a thread of the compiled cut search (and of planes, of the compiled cut points): fewer
# calls, the load still shared when a thread lags.
SEARCH_BLOCKS_PER_THREAD = 2
# Blocks of image columns a thread of the compiled raster.
RASTER_BLOCKS_PER_THREAD = 2

_executor = None
_executorLock = threading.Lock()


def blocks(count: int, perItem: int) -> list[slice]:
    """Slices of range(count) holding about BLOCK_POINTS points each (perItem points per item)."""
    size = max(1, BLOCK_POINTS // max(1, perItem))
    return [slice(start, min(start + size, count)) for start in range(0, count, size)]


def threadBlocks(count: int, perThread: int) -> list[slice]:
    """Slices of range(count), perThread of them a thread (a few large blocks: each costs a kernel call)."""
    size = max(1, -(-count // (perThread * threadCount())))
    return [slice(start, min(start + size, count)) for start in range(0, count, size)]


def _pool() -> ThreadPoolExecutor:
    global _executor
    with _executorLock:
        if _executor is None or _executor._max_workers != threadCount():
            if _executor is not None:  # the thread count changed: the idle threads of the old pool end
                _executor.shutdown(wait=False)
            _executor = ThreadPoolExecutor(max_workers=threadCount(), thread_name_prefix="CurvedSectionsFlattening")
        return _executor


def runBlocks(work, blockList, points: int) -> None:
    """work(block) for every block: on Threads.threadCount() threads (numpy and the kernels release the GIL)
    where there are several blocks and points, in the calling thread otherwise. The calling thread is one of
    them: it and threadCount() - 1 threads of the pool take the blocks in turn, each the next one left when it
    is free (a future a thread, not a block: a future's hand-over costs some 0.03 to 0.1 ms of CPU)."""
    threads = min(threadCount(), len(blockList)) if points >= THREADED_POINTS else 1
    if threads <= 1:
        for block in blockList:
            work(block)
        return
    executor = _pool()
    remaining, lock = iter(blockList), threading.Lock()
    failed = []  # after an error, the threads take no more blocks

    def takeBlocks():
        while not failed:
            with lock:
                block = next(remaining, None)
            if block is None:
                return
            try:
                work(block)
            except BaseException:
                failed.append(True)
                raise
    futures = [executor.submit(takeBlocks) for _ in range(threads - 1)]
    try:
        takeBlocks()
    finally:  # every block done (or abandoned) before returning, the first error raised
        for future in futures:
            future.result()
