"""Blocks of work on threads: the kernels of the smart-return-to-home pair search and check, and the
continuous show check's pair pass over curves.

Kernels release the GIL and run in blocks on ``numba.get_num_threads()`` threads (one in a serve
worker); the results do not depend on the number.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

__all__ = ["in_blocks"]

_BLOCKS_PER_THREAD = 8


def in_blocks(kernel, weights, *args):
    """``kernel(lo, hi, *args)`` over contiguous blocks of ``len(weights)`` items, balanced by
    ``weights`` (or of ``weights`` items of equal work), on ``numba.get_num_threads()`` threads; the
    results in block order."""
    threads = max(1, numba.get_num_threads())
    if np.ndim(weights) == 0:  # a count of items of equal work
        n = int(weights)
        count = max(1, min(n, threads * _BLOCKS_PER_THREAD))
        bounds = np.unique(np.linspace(0, n, count + 1).astype(np.int64))
    else:
        n = len(weights)
        count = max(1, min(n, threads * _BLOCKS_PER_THREAD))
        cumulative = np.cumsum(np.asarray(weights, dtype=np.float64))
        total = cumulative[-1] if n else 0.0
        cuts = np.searchsorted(cumulative, total * np.arange(1, count) / count, side="left") + 1 if n else []
        bounds = np.unique(np.concatenate([[0], np.minimum(cuts, n), [n]]).astype(np.int64))
    pieces = list(zip(bounds[:-1].tolist(), bounds[1:].tolist())) or [(0, 0)]
    if threads == 1 or len(pieces) == 1:
        return [kernel(lo, hi, *args) for lo, hi in pieces]
    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(lambda span: kernel(span[0], span[1], *args), pieces))
