"""glTF accessors to numpy arrays: strides, normalized integers, sparse substitution."""

from __future__ import annotations

import numpy as np

COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class AccessorError(ValueError):
    """An accessor that points outside its buffer or uses an unknown type."""


def _normalize(raw: np.ndarray) -> np.ndarray:
    """Integer components to floats per the glTF spec (signed: max(c / max, -1))."""
    info = np.iinfo(raw.dtype)
    out = raw.astype(np.float64) / info.max
    return np.maximum(out, -1.0) if info.min < 0 else out


def _strided(data: bytes, offset: int, count: int, dtype, width: int, stride: int) -> np.ndarray:
    item = np.dtype(dtype).itemsize
    elem = item * width
    stride = stride or elem
    if count == 0:
        return np.zeros((0, width), dtype=dtype)
    end = offset + stride * (count - 1) + elem
    if offset < 0 or stride < elem or end > len(data):
        raise AccessorError(f"reads bytes {offset}..{end} of a {len(data)}-byte buffer view")
    if stride % item:
        # Rare misaligned stride: gather element by element through a byte view.
        rows = np.frombuffer(data, np.uint8, count=end - offset, offset=offset)
        idx = np.arange(count)[:, None] * stride + np.arange(elem)[None]
        return rows[idx].copy().view(dtype).reshape(count, width)
    return np.lib.stride_tricks.as_strided(
        np.frombuffer(data, dtype, count=(end - offset) // item, offset=offset),
        shape=(count, width),
        strides=(stride, item),
    ).copy()


def read_accessor(gltf, index: int, view_bytes, virtual_budget: int = 1 << 30) -> np.ndarray:
    """Accessor ``index`` → (count, width) array (float64 when normalized or float, else ints).

    ``view_bytes(view_index)`` returns the bytes of a buffer view (and its byteStride).
    Matrices come back flat in glTF's column-major order; callers reshape.
    virtual_budget : most bytes an accessor without a buffer view may describe (it is allocated
    as zeros before sparse values land in it); every other accessor is bounded by its view.
    """
    acc = gltf.accessors[index]
    dtype = COMPONENT_DTYPES.get(acc.componentType)
    width = TYPE_WIDTHS.get(acc.type)
    if dtype is None or width is None:
        raise AccessorError(f"accessor {index} has componentType {acc.componentType}, type {acc.type}")
    count = acc.count
    if acc.bufferView is not None:
        data, stride = view_bytes(acc.bufferView)
        out = _strided(data, acc.byteOffset or 0, count, dtype, width, stride or 0)
    else:
        size = count * width * np.dtype(dtype).itemsize
        if size > virtual_budget:
            raise AccessorError(
                f"describes {size:,} bytes with no buffer view, more than the {virtual_budget:,} "
                "this file can justify"
            )
        out = np.zeros((count, width), dtype=dtype)
    sparse = acc.sparse
    if sparse is not None and sparse.count:
        if sparse.count > count:
            raise AccessorError(f"accessor {index} has {sparse.count} sparse values for {count} elements")
        idx_dtype = COMPONENT_DTYPES.get(sparse.indices.componentType)
        if idx_dtype not in (np.uint8, np.uint16, np.uint32):
            raise AccessorError(
                f"accessor {index} has sparse indices of componentType {sparse.indices.componentType}"
            )
        data, _ = view_bytes(sparse.indices.bufferView)
        idx = _strided(data, sparse.indices.byteOffset or 0, sparse.count, idx_dtype, 1, 0)[:, 0]
        data, _ = view_bytes(sparse.values.bufferView)
        vals = _strided(data, sparse.values.byteOffset or 0, sparse.count, dtype, width, 0)
        if idx.size and int(idx.max()) >= count:
            raise AccessorError(f"accessor {index} has a sparse index beyond its {count} elements")
        out = out.copy()
        out[idx.astype(np.int64)] = vals
    if acc.normalized and np.issubdtype(out.dtype, np.integer):
        return _normalize(out)
    if out.dtype == np.float32:
        with np.errstate(invalid="ignore"):  # a signalling NaN; callers refuse non-finite values
            return out.astype(np.float64)
    return out
