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


def _strided(data, offset: int, count: int, dtype, width: int, stride: int) -> np.ndarray:
    """``count`` elements of ``width`` components from the bytes ``data`` (a buffer view), the
    first at ``offset``, ``stride`` bytes apart (0: tightly packed) → a (count, width) array that
    owns its memory."""
    item = np.dtype(dtype).itemsize
    elem = item * width
    stride = stride or elem
    if count == 0:
        return np.zeros((0, width), dtype=dtype)
    end = offset + stride * (count - 1) + elem
    if offset < 0 or stride < elem or end > len(data):
        raise AccessorError(f"reads bytes {offset}..{end} of a {len(data)}-byte buffer view")
    if stride == elem:  # tightly packed, the common case
        return np.frombuffer(data, dtype, count=count * width, offset=offset).reshape(count, width).copy()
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
    """Accessor ``index`` of a ``pygltflib.GLTF2`` → (count, width) array; see
    :func:`accessor_array`, which this calls with the accessor's properties."""
    a = gltf.accessors[index]
    props = {
        "componentType": a.componentType,
        "type": a.type,
        "count": a.count,
        "bufferView": a.bufferView,
        "byteOffset": a.byteOffset,
        "normalized": a.normalized,
    }
    if a.sparse is not None:
        sp = a.sparse
        props["sparse"] = {
            "count": sp.count,
            "indices": {
                "bufferView": sp.indices.bufferView,
                "byteOffset": sp.indices.byteOffset,
                "componentType": sp.indices.componentType,
            },
            "values": {"bufferView": sp.values.bufferView, "byteOffset": sp.values.byteOffset},
        }
    with np.errstate(invalid="ignore"):  # a signalling NaN in the float cast
        return accessor_array(props, index, view_bytes, virtual_budget)


def accessor_array(acc: dict, index: int, view_bytes, virtual_budget: int = 1 << 30) -> np.ndarray:
    """The accessor whose JSON properties are ``acc`` (number ``index``, for messages) →
    (count, width) array (float64 when normalized or float, else ints).

    ``view_bytes(view_index)`` returns the bytes of a buffer view (and its byteStride).
    Matrices come back flat in glTF's column-major order; callers reshape.
    virtual_budget : most bytes an accessor without a buffer view may describe (it is allocated
    as zeros before sparse values land in it); every other accessor is bounded by its view.
    """
    component = acc.get("componentType")
    dtype = COMPONENT_DTYPES.get(component)
    width = TYPE_WIDTHS.get(acc.get("type"))
    if dtype is None or width is None:
        raise AccessorError(f"accessor {index} has componentType {component}, type {acc.get('type')}")
    count = acc["count"]
    if acc.get("bufferView") is not None:
        data, stride = view_bytes(acc["bufferView"])
        out = _strided(data, acc.get("byteOffset") or 0, count, dtype, width, stride or 0)
    else:
        size = count * width * np.dtype(dtype).itemsize
        if size > virtual_budget:
            raise AccessorError(
                f"describes {size:,} bytes with no buffer view, more than the {virtual_budget:,} "
                "this file can justify"
            )
        out = np.zeros((count, width), dtype=dtype)
    sparse = acc.get("sparse")
    if sparse is not None and sparse.get("count"):
        n = sparse["count"]
        if n > count:
            raise AccessorError(f"accessor {index} has {n} sparse values for {count} elements")
        indices, values = sparse["indices"], sparse["values"]
        idx_dtype = COMPONENT_DTYPES.get(indices.get("componentType"))
        if idx_dtype not in (np.uint8, np.uint16, np.uint32):
            raise AccessorError(
                f"accessor {index} has sparse indices of componentType {indices.get('componentType')}"
            )
        data, _ = view_bytes(indices["bufferView"])
        idx = _strided(data, indices.get("byteOffset") or 0, n, idx_dtype, 1, 0)[:, 0]
        data, _ = view_bytes(values["bufferView"])
        vals = _strided(data, values.get("byteOffset") or 0, n, dtype, width, 0)
        if idx.size and int(idx.max()) >= count:
            raise AccessorError(f"accessor {index} has a sparse index beyond its {count} elements")
        out[idx.astype(np.int64)] = vals
    if acc.get("normalized") and np.issubdtype(out.dtype, np.integer):
        return _normalize(out)
    if out.dtype == np.float32:
        # a signalling NaN warns in this cast unless the caller ignores "invalid" (readers refuse
        # non-finite values anyway): see read_accessor and read_gltf
        return out.astype(np.float64)
    return out
