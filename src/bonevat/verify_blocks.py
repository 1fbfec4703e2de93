"""verify's per-chunk figures: the distances and angles between states, and :class:`ChunkErrors`,
what one mesh's figures over a chunk of times hand to verify's reduction (bonevat.streaming).

lbs and matrix bakes are measured by the compiled chain (:mod:`bonevat.verify_kernel`), dqs and
vertex bakes by whole-mesh states (:func:`bonevat.verify._chain`); both give a ChunkErrors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def squared_distance(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """|a − b|² over an axis of length 3."""
    d = np.moveaxis(a - b, axis, 0)
    np.multiply(d, d, out=d)
    return d[0] + d[1] + d[2]


def distance(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """|a − b| over an axis of length 3 (np.linalg.norm's result, in fewer passes)."""
    return np.sqrt(squared_distance(a, b, axis))


def angle_deg(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """Angle in degrees between vectors over an axis of length 3 (zero vectors: 90°)."""
    (ax, ay, az), (bx, by, bz) = np.moveaxis(a, axis, 0), np.moveaxis(b, axis, 0)
    na = np.maximum(np.sqrt(ax * ax + ay * ay + az * az), 1e-30)
    nb = np.maximum(np.sqrt(bx * bx + by * by + bz * bz), 1e-30)
    return np.degrees(np.arccos(np.clip((ax * bx + ay * by + az * bz) / (na * nb), -1.0, 1.0)))


@dataclass
class ChunkErrors:
    """One mesh's figures over a chunk of times: the error (T, V), each step's largest distance,
    the decoded positions, the normal error in degrees and the velocity error (T, V), or None, and
    where a reference keeps them the rig's positions (T, V, 3).

    ``order``: the vertex of each column of err, nerr and verr when they come a block at a time
    (the blocks' vertices one after the other), and then gpu is (3, T, V) in that order; None:
    columns in vertex order and gpu (T, V, 3)."""

    err: np.ndarray
    step_max: list[float]
    gpu: np.ndarray
    nerr: np.ndarray | None
    verr: np.ndarray | None
    ref: np.ndarray | None = None
    order: np.ndarray | None = None
    #: err's largest value at each time (over the vertices), and each vertex's largest and the first
    #: time it occurs, as err.max(axis=1), err.max(axis=0) and err.argmax(axis=0) give them, where
    #: the kernel that measured err reduced it as it went (columns in vertex order); else None
    reduced: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def in_vertex_order(self, values: np.ndarray) -> np.ndarray:
        """(V,) values of the columns → the same in vertex order."""
        if self.order is None:
            return values.copy()
        out = np.empty_like(values)
        out[self.order] = values
        return out

    def positions(self, k: int) -> np.ndarray:
        """The decoded positions at the chunk's k-th time, (V, 3) float32 in vertex order."""
        if self.order is None:
            return self.gpu[k].astype(np.float32)
        out = np.empty((self.gpu.shape[2], 3), np.float32)
        out[self.order] = self.gpu[:, k].T
        return out
