"""The probe variant of a bake's bonevat.gdshader, and the reading of what it drew.

The probe keeps the bake's library and ``vertex()`` as they are and adds to its end: every vertex of
a points mesh becomes one pixel of an RGBA8 SubViewport whose RGB bytes are 3 of the 12 bytes of the
skinned position (``floatBitsToUint``), so four MultiMesh instances carry one pose and the position
comes back bit for bit. Instance ``i`` draws word ``i % 4`` of sample ``i // 4``; vertex ``v`` of
instance ``i`` is pixel ``i * V + v``, rows counted from NDC y = +1. ``get_image()`` of that
SubViewport returns those rows bottom-up (Godot 4.6 Compatibility, WebGL2): :func:`decode` flips
them back.

Bytes are not albedo: Godot 4.6's Compatibility renderer (drivers/gles3/shaders/scene.glsl) converts
ALBEDO with an approximate ``srgb_to_linear`` (a cubic), multiplies by the exposure and writes
``linear_to_srgb`` (``max(1.055·x^0.416666667 − 0.055, 0)``), which is not its inverse: byte/255
comes back up to 6.8 steps off (55 of 256 bytes change). :func:`byte_albedo` solves those two
formulas for the albedo that lands on the centre of each byte, and the probe takes its albedo from
that table. ``TIME`` becomes the uniform ``bv_probe_time`` (docs/engines/godot.md's probe), so the
clip time is the shader's own ``bv_clip_time(bv_probe_time - coarse, remainder, speed)`` of each instance's
``INSTANCE_CUSTOM``.
"""

from __future__ import annotations

import numpy as np

WORDS = 4  # 12 bytes of position, 3 per pixel

UNIFORMS = """
uniform float bv_probe_time;
uniform ivec2 bv_probe_size;
uniform int bv_probe_vertices;
uniform float bv_probe_lut[256];
varying flat vec3 bv_probe_rgb;

float bv_probe_byte(uvec3 u, int j) {
    uint w = j < 4 ? u.x : (j < 8 ? u.y : u.z);
    return bv_probe_lut[int((w >> uint(8 * (j % 4))) & 255u)];
}

"""

WRITE = """    uvec3 bv_probe_u = floatBitsToUint(bv_p);
    int bv_probe_j = (INSTANCE_ID % 4) * 3;
    bv_probe_rgb = vec3(bv_probe_byte(bv_probe_u, bv_probe_j), bv_probe_byte(bv_probe_u, bv_probe_j + 1),
                        bv_probe_byte(bv_probe_u, bv_probe_j + 2));
    int bv_probe_pixel = INSTANCE_ID * bv_probe_vertices + VERTEX_ID;
    ivec2 bv_probe_xy = ivec2(bv_probe_pixel % bv_probe_size.x, bv_probe_pixel / bv_probe_size.x);
    vec2 bv_probe_cell = (vec2(bv_probe_xy) + 0.5) / vec2(bv_probe_size);
    POSITION = vec4(bv_probe_cell.x * 2.0 - 1.0, 1.0 - bv_probe_cell.y * 2.0, 0.0, 1.0);
    POINT_SIZE = 1.0;
"""

FRAGMENT = """
void fragment() {
    ALBEDO = bv_probe_rgb;
}
"""


def _once(code: str, old: str, new: str) -> str:
    count = code.count(old)
    assert count == 1, f"the bake's shader has {count} of {old!r}, the probe expects 1"
    return code.replace(old, new)


def probe_shader(code: str) -> str:
    """The bake's .gdshader with the probe added (each anchor must be there exactly once)."""
    head = "shader_type spatial;\n"
    code = _once(code, head, head + "render_mode unshaded, fog_disabled;\n")
    code = _once(code, "bv_clip_time(TIME - ", "bv_clip_time(bv_probe_time - ")
    code = _once(code, "\nvoid vertex() {\n", UNIFORMS + "void vertex() {\n")
    code = _once(code, "    TANGENT = bv_t;\n", "    TANGENT = bv_t;\n" + WRITE)
    assert "void fragment()" not in code, "the bake's shader has a fragment() of its own"
    return code + FRAGMENT


def _written(albedo: np.ndarray) -> np.ndarray:
    """What the Compatibility renderer writes for an unshaded ALBEDO, before the 8-bit store."""
    linear = albedo * (albedo * (albedo * 0.305306011 + 0.682171111) + 0.012522878)
    return np.maximum(1.055 * np.power(linear, 0.416666667) - 0.055, 0.0)


def byte_albedo() -> np.ndarray:
    """(256,) float32: the albedo that the renderer writes as byte b, aimed at b's centre."""
    target = np.arange(256) / 255.0
    lo, hi = np.zeros(256), np.full(256, 2.0)
    for _ in range(80):  # bisection: _written is increasing
        mid = (lo + hi) / 2
        below = _written(mid) < target
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    albedo = ((lo + hi) / 2).astype(np.float32)
    albedo[0] = 0.0
    got = np.round(_written(albedo.astype(np.float64)) * 255.0)
    assert np.array_equal(got, np.arange(256)), "the table does not invert the renderer's formulas"
    return albedo


def size(vertices: int, samples: int, width: int = 256) -> tuple[int, int]:
    """The probe image (width, height) for ``samples`` poses of ``vertices`` vertices."""
    return width, -(-vertices * samples * WORDS // width)


def decode(rgba: np.ndarray, vertices: int, samples: int) -> np.ndarray:
    """(samples, V, 3) float32 positions from the probe image's bytes (H, W, 4) as get_image() gave
    them."""
    flat = rgba[::-1].reshape(-1, 4)[: vertices * samples * WORDS, :3]
    words = flat.reshape(samples, WORDS, vertices, 3).transpose(0, 2, 1, 3).reshape(samples, vertices, 12)
    return np.ascontiguousarray(words).view("<f4").reshape(samples, vertices, 3)
