"""Sockets: a bone's animated transform, read from the bake, so a prop follows a hand.

The texture stores each bone's skinning transform D(t) = G(t) · IBM (the bone's world matrix times
its inverse bind, in the bake's frame), the matrix a vertex weighted fully to that bone moves by.
A prop authored in the bone's own space follows the bone by its world matrix

    G(t) = D(t) · bind,   bind = IBM⁻¹ (bonevat.json ``bones[i].bind``, bone → mesh space at rest)

and a prop placed in mesh space at the bind pose (posed in the character's rest hand) by D(t)
alone. Both are formed here as the shaders' ``bv_bone_transform`` forms G: the frames found and
blended as :func:`bonevat.decode.frame_position` and :func:`bonevat.decode.blend` do for skinning,
the blended texels read as one influence of weight 1 reads them (lbs: s R(q / |q|) about the pivot
p; matrix: the stored rows about p; dqs: the dual quaternion divided by its real part's norm), in
the texels' dtype. With D = [A | c], G = [A L | A o + c] for bind = [L | o]; about the pivot
(c = p + m − A p, m = D(p) − p the stored motion) its origin is p + m + A (o − p), o − p the pivot's
float16 rounding, so no large terms cancel.
"""

from __future__ import annotations

import numpy as np

# bonevat.decode re-exports bone_transform from here: the decoder specification (bonevat.decode.spec)
# is imported where used, so either module may be imported first.


def bind_matrices(meta: dict) -> np.ndarray:
    """(B, 4, 4) float64 bind matrices of a bake's bones (``bones[].bind``). Raises ValueError for
    a bake made before bonevat stored them (bake it again to attach props)."""
    bones = meta["bones"]
    if not all("bind" in b for b in bones):
        raise ValueError(
            f"bake '{meta.get('name', '?')}' stores no bind matrices (bones[].bind): bake it again"
        )
    return np.array([b["bind"] for b in bones], dtype=np.float64)


def bone_index(meta: dict, bone) -> np.ndarray:
    """Bone indices (int64 array of bone's shape) of bone names or indices, checked against
    the skeleton."""
    names = [b["name"] for b in meta["bones"]]
    arr = np.asarray(bone)
    if arr.dtype.kind in "US":
        lookup = {n: i for i, n in enumerate(names)}
        missing = sorted({str(n) for n in arr.reshape(-1) if str(n) not in lookup})
        if missing:
            raise KeyError(f"no bone named {', '.join(missing)}; bones are: {', '.join(names)}")
        return np.vectorize(lambda n: lookup[str(n)], otypes=[np.int64])(arr)
    idx = arr.astype(np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= len(names)):
        raise IndexError(f"bone indices must lie in [0, {len(names)})")
    return idx


def _texels(texture, bone, clip, t, loop: bool, interpolate: bool) -> np.ndarray:
    """(N, T, 4) texels of bone[i] in clip[i] at t[i] (1-D int, int, float arrays), blended
    between frames as :meth:`bonevat.decode.BoneTexture.pose` blends them."""
    from bonevat.decode.spec import blend, frame_position

    lay = texture.layout
    ks = np.arange(lay.texels_per_bone)
    rows_a = np.empty(len(t), dtype=np.int64)
    rows_b = np.empty(len(t), dtype=np.int64)
    u = np.empty(len(t), dtype=np.float64)
    for c in np.unique(clip):
        at = clip == c
        rows = texture.clips[int(c)]
        a, b, f = frame_position(rows, t[at], loop)
        rows_a[at], rows_b[at], u[at] = rows.first_row + a, rows.first_row + b, f
    x, y = lay.address(rows_a[:, None], bone[:, None], ks[None, :])
    ta = texture.image[y, x]
    if not interpolate:
        return ta
    x, y = lay.address(rows_b[:, None], bone[:, None], ks[None, :])
    tb = texture.image[y, x]
    return blend(lay.mode, ta, tb, u.astype(ta.dtype)[:, None, None])


def _delta_parts(mode: str, tx: np.ndarray, pivots: np.ndarray):
    """(A (N, 3, 3), c (N, 3), about-pivot motion m (N, 3) or None) of blended texels (N, T, 4):
    D(x) = A x + c, c = p + m − A p in the pivot modes."""
    from bonevat.decode.spec import _cross, rotation_components

    if mode == "lbs":
        q = tx[:, 1, :]
        a = np.moveaxis(rotation_components(q.T), (0, 1), (1, 2)) * tx[:, 0, 3][:, None, None]
        m = tx[:, 0, :3]
    elif mode == "matrix":
        a = tx[:, :3, :3]
        m = tx[:, :3, 3]
    elif mode == "dqs":
        real, dual = tx[:, 0, :], tx[:, 1, :]
        inv = 1.0 / np.sqrt(np.sum(real * real, axis=-1, keepdims=True))
        real, dual = real * inv, dual * inv
        rv, rw, dv, dw = real[:, :3], real[:, 3:4], dual[:, :3], dual[:, 3:4]
        a = np.moveaxis(rotation_components(real.T), (0, 1), (1, 2))
        return a, 2.0 * (rw * dv - dw * rv + _cross(rv, dv)), None
    else:
        raise ValueError(f"the {mode} mode has no bones to attach to")
    c = pivots + m - _product(a, pivots[..., None])[..., 0]
    return a, c, m


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (N, 3, 3) times b (N, 3, K), the sum over j left to right as a shader's dot products
    add it: the same numbers whatever N (a batched matmul rounds by its blocking)."""
    return (
        a[:, :, 0, None] * b[:, None, 0, :]
        + a[:, :, 1, None] * b[:, None, 1, :]
        + a[:, :, 2, None] * b[:, None, 2, :]
    )


def _broadcast(texture, meta, bone, clip, t):
    bone = bone_index(meta, bone) if meta is not None else np.asarray(bone, dtype=np.int64)
    b, c, tt = np.broadcast_arrays(bone, np.asarray(clip, dtype=np.int64), np.asarray(t, dtype=np.float64))
    if c.size and (c.min() < 0 or c.max() >= len(texture.clips)):
        raise IndexError(f"clip indices must lie in [0, {len(texture.clips)})")
    return b.shape, b.reshape(-1), c.reshape(-1), tt.reshape(-1)


def _texture_and_meta(tex_or_bake):
    """A BakeFiles (texture and metadata) or a bare BoneTexture (no metadata)."""
    if hasattr(tex_or_bake, "texture") and hasattr(tex_or_bake, "meta"):
        return tex_or_bake.texture, tex_or_bake.meta
    return tex_or_bake, None


def bone_delta(tex_or_bake, bone, clip, t, loop: bool = True, interpolate: bool = True) -> np.ndarray:
    """D(t), (..., 4, 4) in the texels' dtype: the transform the bake skins a vertex weighted fully
    to ``bone`` with (bone → its pose, in mesh space), at clip time t (seconds from the clip's start).

    ``bone`` (indices, or names with a BakeFiles), ``clip`` (indices) and ``t`` broadcast together:
    one bone of many instances at their own times, or many bones at one time."""
    texture, meta = _texture_and_meta(tex_or_bake)
    shape, b, c, tt = _broadcast(texture, meta, bone, clip, t)
    tx = _texels(texture, b, c, tt, loop, interpolate)
    a, cc, _ = _delta_parts(texture.layout.mode, tx, texture.pivots[b].astype(tx.dtype))
    out = np.zeros((len(b), 4, 4), tx.dtype)
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = a, cc, 1.0
    return out.reshape((*shape, 4, 4))


def bone_transform(
    tex_or_bake, bone, clip, t, loop: bool = True, interpolate: bool = True, bind: np.ndarray | None = None
) -> np.ndarray:
    """G(t) = D(t) · bind, (..., 4, 4) in the texels' dtype: the bone's world matrix as the bake
    draws the character (bone space → model space; a prop authored in the bone's space, moved by
    G · offset, follows the bone), as ``bv_bone_transform`` computes it.

    ``tex_or_bake``: a :class:`bonevat.io.bake_reader.BakeFiles` (binds from its metadata, bones by
    name or index), or a :class:`bonevat.decode.BoneTexture` with ``bind`` (B, 4, 4). ``bone``,
    ``clip`` and ``t`` broadcast together (see :func:`bone_delta`). A bake with extracted root
    motion holds the character in place: move G by the root motion as the instance is moved
    (:func:`bonevat.decode.root_apply`)."""
    texture, meta = _texture_and_meta(tex_or_bake)
    if bind is None:
        if meta is None:
            raise ValueError("bone_transform of a bare BoneTexture needs bind= (bonevat.json bones[].bind)")
        bind = bind_matrices(meta)
    shape, b, c, tt = _broadcast(texture, meta, bone, clip, t)
    tx = _texels(texture, b, c, tt, loop, interpolate)
    dt = tx.dtype
    mode = texture.layout.mode
    piv = texture.pivots[b].astype(dt)
    a, cc, m = _delta_parts(mode, tx, piv)
    lin = np.asarray(bind, np.float64)[b, :3, :3].astype(dt)
    origin = np.asarray(bind, np.float64)[b, :3, 3]
    out = np.zeros((len(b), 4, 4), dt)
    out[:, :3, :3] = _product(a, lin)
    if m is None:  # dqs: about the mesh origin
        out[:, :3, 3] = _product(a, origin.astype(dt)[..., None])[..., 0] + cc
    else:  # about the pivot: p + m + A (o − p)
        near = (origin - texture.pivots[b].astype(np.float64)).astype(dt)
        out[:, :3, 3] = piv + m + _product(a, near[..., None])[..., 0]
    out[:, 3, 3] = 1.0
    return out.reshape((*shape, 4, 4))
