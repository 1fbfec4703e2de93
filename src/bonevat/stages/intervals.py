"""The rate search's midpoint differences, each frame interval's formed once per clip.

The rate search measures several grids of one clip (:mod:`bonevat.stages.grids`): a multiple of the
key rate, the next one down, that multiple again as a single section (whose times are computed
another way and so differ from the even grid's in the last bits at some frames, not at most), and
sectioned grids that keep many of their sections from one refinement to the next. Many of their
frame intervals are the same three times, bit for bit (on bench_bake.py's library, 59 % of the
intervals the search forms are distinct). An interval's difference — the mode's blend of its two
frames' transforms less its midpoint's transform — is a function of those three times alone:

* the hierarchy is posed time by time: a time's pose does not depend on the other times sampled in
  the same call, provided the call takes the same paths as the whole grid's would. The paths chosen
  by a call's size (the rigid poser from :data:`bonevat.sample.RIGID_MIN_BONE_FRAMES` bone-frames,
  the compiled kernels by :func:`bonevat.jit.use_kernels`) are kept by padding a call to the whole
  grid's side of every threshold; a clip the rigid poser does not take (a matrix rig, a cubic
  rotation through zero at some time) shares nothing, so the matrix poser's grouping plays no part;
* the encoders make each bone's quaternion signs continuous along the times of one call, each flip
  decided by two neighbouring times alone. A run of consecutive intervals is sampled as the grid's
  own run of times, so within it the flips are the grid's and the run's quaternions are the grid's
  or all negated; a difference is even in them (a blend of negated quaternions is the negated blend,
  exactly, and every rotation entry is a product of two components), so it is the grid's bit for bit.

:data:`SHARED` off forms every grid's differences whole, as before (tests/test_bake_shortcuts.py
compares the two bakes).
"""

from __future__ import annotations

import numpy as np

from bonevat.kernels.midpoints import gather_columns

#: Form each frame interval's difference once per clip (off: every grid whole).
SHARED = True
#: The most memory one clip's differences take (a clip past it forms its next grids whole).
STORE_BYTES = 1 << 28


class IntervalStore:
    """One clip's differences by their intervals' three times: ``diffs(times, form, paths)``.

    Each formed call's (B, 3, 4, n) array is kept as it came (a chunk, not copied into one table); a
    grid's intervals are gathered from the chunks that hold them, or returned as the chunk itself
    where one call formed exactly them."""

    def __init__(self, clip, mode: str):
        self.clip, self.mode = clip, mode
        self.index: dict[bytes, int] = {}  # an interval's slot: the chunks' columns numbered in turn
        self.chunks: list[np.ndarray] = []  # (B, 3, 4, n) each: frames last, as the skin reads
        self.firsts: list[int] = []  # each chunk's first slot
        self.used = 0  # intervals stored (the memory cap counts them)
        self.slots = 0  # columns of every chunk
        self.shared = True  # False once a call did not take the rigid poser

    def diffs(self, times: np.ndarray, form, paths, whole: int | None = None) -> np.ndarray:
        """(B, 3, 4, I): every interval's difference of ``times`` (frames at even indices, midpoints
        at odd), frames last. form(times) → (the same of those times, whether the rigid poser posed
        them); paths(n) → the choices a call of n times makes by its size; whole : the times of the
        grid these are a run of (default: these)."""
        intervals = (len(times) - 1) // 2
        whole = len(times) if whole is None else whole
        if not self.shared:
            return _formed(times, form, paths, whole)[0]
        keys = _keys(times)
        at = np.fromiter((self.index.get(k, -1) for k in keys), dtype=np.int64, count=intervals)
        missing = np.flatnonzero(at < 0)
        if not len(missing):
            return self._gather(at)
        per_interval = self.chunks[0][..., 0].nbytes if self.chunks else 0
        if (self.used + len(missing)) * per_interval > STORE_BYTES:
            self.shared = False  # a clip's grids past the memory kept for them: each formed whole
            return _formed(times, form, paths, whole)[0]
        sub, slots = (times, None) if len(missing) == intervals else _runs(times, missing)
        if len(sub) > whole and paths(len(sub)) != paths(whole):
            sub, slots = times, None  # runs apart would take more times than the grid: its own call
        diff, rigid = _formed(sub, form, paths, whole)
        if not rigid:  # a time the rigid poser refuses: the whole grid takes the matrix poser
            self.shared = False
            return diff if slots is None else _formed(times, form, paths, whole)[0]
        diff = np.ascontiguousarray(diff)
        if slots is None:
            self._add(keys, diff, np.arange(intervals))
            return diff
        self._add([keys[i] for i in missing], diff, slots)
        at = np.fromiter((self.index[k] for k in keys), dtype=np.int64, count=intervals)
        return self._gather(at)

    def _add(self, keys: list[bytes], diff: np.ndarray, columns: np.ndarray) -> None:
        """Keep ``diff`` (B, 3, 4, n) as a chunk; keys[j] is its column columns[j]."""
        first = self.slots
        self.chunks.append(diff)
        self.firsts.append(first)
        for k, c in zip(keys, columns.tolist(), strict=True):
            self.index.setdefault(k, first + c)
        self.slots += diff.shape[-1]
        self.used += len(keys)

    def _gather(self, at: np.ndarray) -> np.ndarray:
        """(B, 3, 4, len(at)) the columns of slots ``at``: a chunk itself where ``at`` is all of it."""
        chunk = np.searchsorted(self.firsts, at, side="right") - 1
        one = int(chunk[0])
        whole = self.chunks[one]
        if (chunk == one).all() and len(at) == whole.shape[-1]:
            cols = at - self.firsts[one]
            if (cols == np.arange(len(at))).all():
                return whole
        out = np.empty((*whole.shape[:-1], len(at)))
        rows = out.reshape(-1, len(at))
        for k in np.unique(chunk).tolist():
            where = np.flatnonzero(chunk == k)
            src = self.chunks[k]
            gather_columns(src.reshape(-1, src.shape[-1]), at[where] - self.firsts[k], where, rows)
        return out


def _keys(times: np.ndarray) -> list[bytes]:
    """Each interval's (start, midpoint, end) times as bytes."""
    t = np.ascontiguousarray(times, dtype=np.float64)
    triples = np.lib.stride_tricks.as_strided(t, ((len(t) - 1) // 2, 3), (16, 8))
    return np.ascontiguousarray(triples).view("V24").ravel().tolist()


def _runs(times: np.ndarray, missing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The times of the runs of consecutive ``missing`` intervals, each run the grid's own times, one
    more time between two runs (the next run's first: an interval of no use, which keeps frames at
    even indices), and where each missing interval is among the result's intervals."""
    breaks = np.flatnonzero(np.diff(missing) > 1)
    firsts = np.concatenate([missing[:1], missing[breaks + 1]])
    lasts = np.concatenate([missing[breaks], missing[-1:]])
    pieces, slots, at = [], [], 0
    for first, last in zip(firsts, lasts, strict=True):
        if pieces:
            pieces.append(times[2 * first : 2 * first + 1])
            at += 1
        pieces.append(times[2 * first : 2 * last + 3])
        slots.append(np.arange(at, at + last - first + 1))
        at += last - first + 1
    return np.concatenate(pieces), np.concatenate(slots)


def _formed(sub: np.ndarray, form, paths, whole: int):
    """form(sub) on ``sub`` with its last time repeated until a call of it takes the paths a call of
    ``whole`` times takes (each threshold is crossed once, upwards), the repeats' intervals dropped."""
    want = paths(whole)
    n = len(sub)
    if paths(n) == want:
        return form(sub)
    lo, hi = n, max(whole, n)  # paths(hi) == want: the smallest such count, each choice monotone in n
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if paths(mid) == want:
            hi = mid
        else:
            lo = mid
    hi += (hi - n) % 2  # whole intervals: frames stay at even indices
    diff, rigid = form(np.concatenate([sub, np.full(hi - n, sub[-1])]))
    return diff[..., : (n - 1) // 2], rigid
