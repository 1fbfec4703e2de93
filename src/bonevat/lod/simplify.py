"""meshoptimizer's ``meshopt_simplifyWithAttributes``, called with its C signature declared.

The PyPI ``meshoptimizer`` package (0.2.30a0, bundling the meshoptimizer 0.23 library) declares
ctypes argument and result types for ``meshopt_simplify`` but not for
``meshopt_simplifyWithAttributes`` (meshoptimizer/_loader.py, ``setup_function_signatures``), so
its ``simplify_with_attributes`` cannot pass the ``float target_error``: ctypes refuses a Python
float without a declared type (ArgumentError). bonevat loads the same bundled shared library and
declares the signature of ``src/meshoptimizer.h`` here, on its own handle, leaving the package's
untouched.
"""

from __future__ import annotations

import ctypes
import glob
import os
from dataclasses import dataclass
from functools import cache

import numpy as np

#: meshoptimizer.h (0.23): attribute_count must be <= 32; the attribute stride at most 256 bytes
MAX_ATTRIBUTES = 32
#: meshopt_SimplifyLockBorder: keep vertices on open borders where they are
LOCK_BORDER = 1

_u32p = ctypes.POINTER(ctypes.c_uint)
_f32p = ctypes.POINTER(ctypes.c_float)
_u8p = ctypes.POINTER(ctypes.c_ubyte)
_size = ctypes.c_size_t


@cache
def library() -> ctypes.CDLL:
    """The meshoptimizer shared library the ``meshoptimizer`` package ships, with
    ``meshopt_simplifyWithAttributes`` declared (a handle of bonevat's own)."""
    import meshoptimizer

    folder = os.path.dirname(meshoptimizer.__file__)
    found = sorted(
        glob.glob(os.path.join(folder, "_meshoptimizer*.so"))
        + glob.glob(os.path.join(folder, "_meshoptimizer*.pyd"))
    )
    if not found:
        raise ImportError(f"no meshoptimizer shared library in {folder}")
    lib = ctypes.CDLL(found[0])
    fn = lib.meshopt_simplifyWithAttributes
    # size_t meshopt_simplifyWithAttributes(unsigned int* destination, const unsigned int* indices,
    #   size_t index_count, const float* vertex_positions, size_t vertex_count,
    #   size_t vertex_positions_stride, const float* vertex_attributes, size_t vertex_attributes_stride,
    #   const float* attribute_weights, size_t attribute_count, const unsigned char* vertex_lock,
    #   size_t target_index_count, float target_error, unsigned int options, float* result_error)
    fn.argtypes = [_u32p, _u32p, _size, _f32p, _size, _size, _f32p, _size, _f32p, _size, _u8p, _size,
                   ctypes.c_float, ctypes.c_uint, _f32p]  # fmt: skip
    fn.restype = _size
    return lib


@dataclass(frozen=True)
class Simplified:
    """indices : (I,) uint32 into the input's vertices; error : meshoptimizer's resulting error
    (relative to the mesh extents, attributes included)."""

    indices: np.ndarray
    error: float


def simplify_with_attributes(
    indices: np.ndarray,
    positions: np.ndarray,
    attributes: np.ndarray,
    weights: np.ndarray,
    lock: np.ndarray | None,
    target_index_count: int,
    target_error: float = float(np.finfo(np.float32).max),
    options: int = 0,
) -> Simplified:
    """Simplify the triangle list ``indices`` toward ``target_index_count`` indices.

    positions : (V, 3); attributes : (V, A) with A <= 32; weights : (A,) >= 0, the priority of each
    attribute against position (meshoptimizer: a change of 1/weight in an attribute over a
    distance d counts about as a change of d in position); lock : (V,) bool, vertices that stay
    where they are, or None. The result indexes the input vertices (a subset of them).
    """
    idx = np.ascontiguousarray(indices, dtype=np.uint32).ravel()
    pos = np.ascontiguousarray(positions, dtype=np.float32)
    attr = np.ascontiguousarray(attributes, dtype=np.float32)
    w = np.ascontiguousarray(weights, dtype=np.float32).ravel()
    vcount = len(pos)
    if pos.shape != (vcount, 3):
        raise ValueError(f"positions must be (V, 3), not {pos.shape}")
    if attr.ndim != 2 or len(attr) != vcount or attr.shape[1] != len(w):
        raise ValueError(f"attributes {attr.shape} do not match {vcount} vertices and {len(w)} weights")
    if not 0 < len(w) <= MAX_ATTRIBUTES:
        raise ValueError(f"meshoptimizer takes 1 to {MAX_ATTRIBUTES} attributes, not {len(w)}")
    if np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError("attribute weights must be finite and >= 0")
    if len(idx) % 3:
        raise ValueError(f"{len(idx)} indices are not a triangle list")
    if len(idx) and int(idx.max()) >= vcount:
        raise ValueError(f"an index ({int(idx.max())}) is out of range for {vcount} vertices")
    lock_arr = None
    if lock is not None:
        lock_arr = np.ascontiguousarray(np.asarray(lock, dtype=bool).astype(np.uint8))
        if lock_arr.shape != (vcount,):
            raise ValueError(f"lock must be ({vcount},), not {lock_arr.shape}")
    dest = np.zeros(max(len(idx), 3), np.uint32)  # worst case: index_count elements
    err = ctypes.c_float(0.0)
    n = library().meshopt_simplifyWithAttributes(
        dest.ctypes.data_as(_u32p),
        idx.ctypes.data_as(_u32p),
        len(idx),
        pos.ctypes.data_as(_f32p),
        vcount,
        pos.strides[0],
        attr.ctypes.data_as(_f32p),
        attr.strides[0] if attr.shape[1] > 0 else 4,
        w.ctypes.data_as(_f32p),
        len(w),
        None if lock_arr is None else lock_arr.ctypes.data_as(_u8p),
        int(target_index_count),
        float(target_error),
        int(options),
        ctypes.byref(err),
    )
    if n > len(idx):
        raise RuntimeError(f"meshoptimizer returned {n} indices for {len(idx)} given")
    return Simplified(dest[:n].copy(), float(err.value))
