"""The sections' dynamic programme (:func:`bonevat.stages.sections.best_sections`) as a compiled loop.

:func:`best_sections` in numpy is its specification: the same float64 sums (a run's frames, an
integer, added to a cost), the same choice among equal costs (the first smallest, as ``np.argmin``
takes it) per count of runs, so the same runs (tests/test_rates.py compares them on cases full of
ties). A clip of 20 key intervals takes about 20 numpy steps of a few arrays each; the loop here
takes a few microseconds.
"""

from __future__ import annotations

import numpy as np

from bonevat.jit import kernel


@kernel
def _programme(need, cum, limit, cost, back):  # pragma: no cover - compiled
    """cost[s, i], back[s, i]: the fewest frames covering blocks [0, i) in s runs, and where the last
    run starts; cost[0, 0] = 0 and every other cost +inf on entry."""
    n = need.shape[0]
    run = np.empty(n)
    for i in range(1, n + 1):
        top = need[i - 1]
        for j in range(i - 1, -1, -1):  # runs (j, i]: their largest need, longest last
            if need[j] > top:
                top = need[j]
            run[j] = float((cum[i] - cum[j]) * top)
        for s in range(1, limit + 1):
            best = cost[s - 1, 0] + run[0]
            at = 0
            for j in range(1, i):
                t = cost[s - 1, j] + run[j]
                if t < best:
                    best = t
                    at = j
            cost[s, i] = best
            back[s, i] = at


def programme(need: np.ndarray, widths: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray]:
    """(limit + 1, n + 1) costs and back pointers of the programme over ``need`` (n,) blocks of
    ``widths`` (n,) key intervals with at most ``limit`` runs."""
    need = np.ascontiguousarray(need, dtype=np.int64)
    cum = np.concatenate([[0], np.cumsum(np.asarray(widths, dtype=np.int64))])
    cost = np.full((limit + 1, len(need) + 1), np.inf)
    back = np.zeros((limit + 1, len(need) + 1), dtype=np.int64)
    cost[0, 0] = 0.0
    _programme(need, cum, limit, cost, back)
    return cost, back
