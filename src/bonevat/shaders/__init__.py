"""Skinning shaders: one template per language, specialised for a bake.

A template holds every mode and index layout; ``//#if NAME`` … ``//#endif`` lines keep the block
when NAME is the bake's mode or influence layout (or a feature: ``pivot``, ``root-extract``,
``sections``), ``//#if !NAME`` when it is not, and ``@KEY@`` placeholders take the texture
layout and the clip table. Frame interpolation stays a switch of the language itself
(``BV_INTERPOLATE``), so users can turn it off without re-baking.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

from bonevat import __version__
from bonevat.encode.layout import BONE_MODES, TEXEL_LAYOUTS
from bonevat.encode.texture import ADDRESS_CONSTANTS, TextureLayout

#: language → (template file, emitted file name, profile note)
LANGUAGES = {
    "wgsl": ("bonevat.wgsl", "bonevat.wgsl", "WebGPU"),
    "glsl": ("bonevat.glsl", "bonevat.glsl", "GLSL 4.50 / GLSL ES 3.00"),
    "hlsl": ("bonevat.hlsl", "bonevat.hlsl", "HLSL"),
}


def template(name: str) -> str:
    return resources.files("bonevat.shaders").joinpath("templates", name).read_text()


def _float(x: float) -> str:
    text = f"{float(x):.9g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _keep(lines: list[str], active: set[str]) -> list[str]:
    out, keep = [], True
    for line in lines:
        tag = line.strip()
        if tag.startswith("//#if !"):  # kept when NAME is not active
            keep = tag[7:].strip() not in active
        elif tag.startswith("//#if "):
            keep = tag[6:].strip() in active
        elif tag == "//#endif":
            keep = True
        elif keep:
            out.append(line)
    return out


#: How each language declares an integer local (HLSL: unsigned, as its texel index is).
_INT_LOCAL = {"wgsl": "let {} = {};", "glsl": "int {} = {};", "hlsl": "uint {} = {};"}


def address_code(language: str, layout: TextureLayout, k_outside: bool = True) -> str:
    """The body of ``bv_fetch`` up to the load: the layout's :data:`ADDRESSING` statements in
    ``language``, ending with locals ``x`` and ``y`` (integer division of non-negative ints is
    the same in WGSL, GLSL and HLSL)."""
    consts = re.compile(r"\b(" + "|".join(ADDRESS_CONSTANTS) + r")\b")
    lines = [f"// texture.layout.address ({layout.addressing}) at k = 0, evaluated as bonevat.decode does"]
    for target, expr in layout.statements:
        if layout.blocks == 1:
            # one column block: every line is above ``height``, so ``block`` is 0 and drops out
            if target == "block":
                lines.append("// (one column block: block = 0)")
                continue
            expr = re.sub(r"^block \* \w+ \+ | - block \* \w+$", "", expr)
        expr = re.sub(r" \+ k$", "", expr) if k_outside else expr
        expr = consts.sub(lambda m: "BV_" + m.group(1).upper(), expr.replace("//", "/"))
        lines.append(_INT_LOCAL[language].format(target, expr))
    return "\n    ".join(lines)


#: The joint-space fade's two shaders (``specialize(..., joint=...)``): "pass" the library with the
#: pose pass (``bv_pose_pass``, its bindings declared), "draw" the library with ``bv_skin_pose``.
JOINT_PARTS = ("pass", "draw")


def specialize(language: str, meta: dict, bind_table: bool = True, joint: str | None = None) -> str:
    """The shader source of ``language`` for the bake described by ``meta`` (bonevat.json).
    ``bind_table=False`` leaves out the sockets' constant table of bind matrices and its ``bv_bind``:
    the host declares ``bv_bind(bone)`` itself, reading the matrices from a buffer or a texture.
    With ``joint`` (one of :data:`JOINT_PARTS`) also the joint-space cross-fade's part (a bake
    without bones[].bind and parent has none: ValueError)."""
    if language not in LANGUAGES:
        raise ValueError(f"unknown shader language {language!r}")
    if joint is not None and joint not in JOINT_PARTS:
        raise ValueError(f"joint must be one of {JOINT_PARTS}, not {joint!r}")
    src, _, profile = LANGUAGES[language]
    lay = meta["texture"]["layout"]
    layout = TextureLayout.from_dict(meta["mode"], lay)
    clips = meta["clips"]
    values = {
        "VERSION": __version__,
        "PROFILE": profile,
        "NAME": meta["name"],
        "MODE": meta["mode"],
        "HEIGHT": str(lay["height"]),
        "BLOCK_WIDTH": str(lay["block_width"]),
        "TEXELS_PER_BONE": str(lay["texels_per_bone"]),
        "SLOTS_PER_ROW": str(layout.slots_per_row),
        "ROWS_PER_FRAME": str(layout.rows_per_frame),
        "ADDRESS": address_code(language, layout),
        "TEXTURE_ROWS": str(meta["texture"]["height"]),
        "CLIPS": str(len(clips)),
        "FIRST_ROW": ", ".join(str(c["first_row"]) for c in clips),
        "FRAMES": ", ".join(str(c["frames"]) for c in clips),
        # a clip of one frame, or with no period to loop over, holds its first frame: rate 0, period 1
        "RATE": ", ".join(_float(c["rate"] if _plays(c) else 0.0) for c in clips),
        "DURATION": ", ".join(_float(c["duration"]) for c in clips),
        "PERIOD": ", ".join(_float(c["loop_period"] if _plays(c) else 1.0) for c in clips),
        "CLIP_TABLE": ", ".join(
            _VEC4[language].format(
                ", ".join(
                    _float(x)
                    for x in (
                        c["first_row"],
                        c["frames"] - 1,
                        _clock(c) if _plays(c) else 0.0,
                        c["loop_period"] * _clock(c) if _plays(c) else 1.0,
                    )
                )
            )
            for c in clips
        ),
        **_pivot_values(language, meta, layout),
        **_root_values(meta),
        **_section_values(language, clips),
        **_socket_values(language, meta),
    }
    active = {meta["mode"], meta["meshes"]["influences"]["layout"]}
    if any("sections" in c for c in clips):
        active.add("sections")
    if TEXEL_LAYOUTS[meta["mode"]].pivot:
        active.add("pivot")
    if (meta.get("root_motion") or {}).get("mode") == "extract":
        active.add("root-extract")
    if _socket_values(language, meta):
        active |= {"sockets", f"sockets-{meta['mode']}"} | ({"sockets-table"} if bind_table else set())
    if joint is not None:
        from bonevat.decode.spec import joint_skeleton

        joint_skeleton(meta)  # raises for a bake without what the pass reads
        values["JOINTS"] = str(len(meta["bones"]))
        active |= {"joint", f"joint-{joint}", f"joint-{joint}-{meta['mode']}"}
    elif language in ("glsl", "hlsl") and _socket_values(language, meta):
        # a bake with bind matrices: the shipped GLSL and HLSL carry bv_skin_pose behind
        # BV_JOINT_POSE (0 unless the host defines it), so a host opts in without another file
        values["JOINTS"] = str(len(meta["bones"]))
        active |= {"joint", "joint-draw", f"joint-draw-{meta['mode']}", "joint-guard"}
    text = "\n".join(_keep(template(src).splitlines(), active)) + "\n"
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    return text


def _clock(clip: dict) -> float:
    """What the clip table's third entry multiplies time by: frames per second, or, for frames in
    sections, key intervals per second (the sections then give the frame)."""
    return clip["sections"]["key_rate"] if "sections" in clip else clip["rate"]


#: Key of a shader's unused sections: past any clip's key intervals
SECTION_PAST = 1.0e30
#: How each language declares the sections' keys (one or two vec4 per clip) and counts those at or
#: before x: the row of the clip's section (its first section, at key 0, has no key).
_SECTION_KEYS = {
    "glsl": (
        ("const vec4 BV_SECTION_KEY[BV_CLIPS] = vec4[BV_CLIPS]({keys});", "{}"),
        ("const mat4 BV_SECTION_KEY[BV_CLIPS] = mat4[BV_CLIPS]({keys});", "mat4({}, vec4(0.0), vec4(0.0))"),
        "float n = dot(step(BV_SECTION_KEY[clip], vec4(x)), vec4(1.0));",
        "mat4 k = BV_SECTION_KEY[clip];\n"
        "    float n = dot(step(k[0], vec4(x)) + step(k[1], vec4(x)), vec4(1.0));",
    ),
    "hlsl": (
        ("static const float4 BV_SECTION_KEY[{clips}] = {{{keys}}};", "{}"),
        ("static const float2x4 BV_SECTION_KEY[{clips}] = {{{keys}}};", "float2x4({})"),
        "float n = dot(step(BV_SECTION_KEY[clip], x.xxxx), float4(1.0, 1.0, 1.0, 1.0));",
        "float2x4 k = BV_SECTION_KEY[clip];\n"
        "    float n = dot(step(k[0], x.xxxx) + step(k[1], x.xxxx), float4(1.0, 1.0, 1.0, 1.0));",
    ),
    "wgsl": (
        ("const BV_SECTION_KEY = array<vec4<f32>, {clips}>({keys});", "{}"),
        ("const BV_SECTION_KEY = array<mat2x4<f32>, {clips}>({keys});", "mat2x4<f32>({})"),
        "let n = dot(step(BV_SECTION_KEY[clip], vec4<f32>(x)), vec4<f32>(1.0));",
        "let k = BV_SECTION_KEY[clip];\n"
        "    let n = dot(step(k[0], vec4<f32>(x)) + step(k[1], vec4<f32>(x)), vec4<f32>(1.0));",
    ),
}
#: How each language writes a vec2 constant.
_VEC2 = {"wgsl": "vec2<f32>({})", "glsl": "vec2({})", "hlsl": "float2({})"}


def _section_values(language: str, clips: list[dict]) -> dict[str, str]:
    """The templates' sections placeholders: ``SECTION_ROWS`` rows per clip, 5 where every clip
    has at most 5 sections, else 8 (bonevat.stages.sections.MAX_SECTIONS); ``SECTIONS``: each
    section's row (F − K·m, m), the frame at key-interval time x being (F − K·m) + x·m (a clip of
    even frames: one row, (0, 1)); ``SECTION_KEY_DECL``: the sections' first keys K after the
    first section's, one vec4 per clip (5 rows) or two (8, in one matrix: one table lookup),
    unused ones :data:`SECTION_PAST`; ``SECTION_ROW``: ``n``, the count of those at or before x,
    the row's index in the clip."""
    runs = [c["sections"]["runs"] if "sections" in c else [[0, 0, 1]] for c in clips]
    most = max((len(r) for r in runs), default=1)
    rows_per_clip = 5 if most <= 5 else 8
    if most > 8:
        raise ValueError(f"a clip has {most} sections, more than 8")
    vectors = 1 if rows_per_clip == 5 else 2
    keys, rows = [], []
    for r in runs:
        keys += [k for k, _, _ in r[1:]] + [SECTION_PAST] * (4 * vectors - len(r) + 1)
        rows += [(f - k * m, m) for k, f, m in r] + [(0, 0)] * (rows_per_clip - len(r))
    vec4 = [
        _VEC4[language].format(", ".join(_float(x) for x in keys[i : i + 4])) for i in range(0, len(keys), 4)
    ]
    one, two, count_one, count_two = _SECTION_KEYS[language]
    decl, per_clip = one if vectors == 1 else two
    clip_keys = [per_clip.format(", ".join(vec4[i : i + vectors])) for i in range(0, len(vec4), vectors)]
    return {
        "SECTION_ROWS": str(rows_per_clip),
        "SECTION_KEY_DECL": decl.format(clips=len(clips), keys=", ".join(clip_keys)),
        "SECTION_ROW": count_one if vectors == 1 else count_two,
        "SECTIONS": ", ".join(_VEC2[language].format(", ".join(_float(x) for x in r)) for r in rows),
    }


def _plays(clip: dict) -> bool:
    """Whether a clip has two frames or more and a period to loop over (else it holds one frame)."""
    return clip["frames"] > 1 and clip["loop_period"] > 0


#: How each language writes a vec4 constant.
_VEC4 = {"wgsl": "vec4<f32>({})", "glsl": "vec4({})", "hlsl": "float4({})"}


def _pivot_values(language: str, meta: dict, layout: TextureLayout) -> dict[str, str]:
    """``SLOTS`` and ``PIVOTS``: every slot's pivot (x, y, z, 0) as the pivot row stores it
    (bonevat.json's bones[i].pivot; slots past the bones, e.g. a root-motion curve, get 0)."""
    pivots = [b["pivot"] for b in meta["bones"]]
    pivots += [[0.0, 0.0, 0.0]] * (layout.bones - len(pivots))
    text = ", ".join(_VEC4[language].format(", ".join(_float(c) for c in (*p, 0.0))) for p in pivots)
    return {"SLOTS": str(layout.bones), "PIVOTS": text}


def _root_values(meta: dict) -> dict[str, str]:
    """Placeholders of the templates' rootmotion section: the curve's slot and each clip's
    displacement per loop (x, z, yaw), or nothing where the bake keeps root motion in the bones."""
    rm = meta.get("root_motion") or {}
    if rm.get("mode") != "extract":
        return {}
    disp = [c["root_motion"]["displacement"] for c in meta["clips"]]
    return {
        "ROOT_SLOT": str(rm["slot"]),
        **{f"ROOT_{k}": ", ".join(_float(d[i]) for d in disp) for i, k in enumerate(("DX", "DZ", "DYAW"))},
    }


#: How each language writes a 4×4 constant from its 16 values (GLSL and WGSL fill columns, HLSL rows).
_MAT4 = {"wgsl": "mat4x4<f32>({})", "glsl": "mat4({})", "hlsl": "float4x4({})"}


def _socket_values(language: str, meta: dict) -> dict[str, str]:
    """Placeholders of the templates' sockets section: ``BONES`` and ``BINDS``, every bone's bind
    matrix [L | o] (bonevat.json bones[i].bind) as L's columns then (o, 1) — a GLSL or WGSL matrix's
    columns, an HLSL one's rows (its table is the transpose) — or nothing for a bake written before
    bonevat stored bind matrices (its shaders then have no bv_bone_transform)."""
    bones = meta["bones"]
    if not bones or not all("bind" in b for b in bones):
        return {}
    mats = []
    for b in bones:
        m = b["bind"]
        cols = [[m[r][c] for r in range(3)] + [0.0] for c in range(3)] + [[m[r][3] for r in range(3)] + [1.0]]
        if language == "glsl":  # column vectors: Godot's shading language has no 16-scalar mat4
            text = ", ".join(f"vec4({', '.join(_float(x) for x in col)})" for col in cols)
        else:
            text = ", ".join(_float(x) for col in cols for x in col)
        mats.append(_MAT4[language].format(text))
    return {"BONES": str(len(bones)), "BINDS": ", ".join(mats)}


THREE_JS = "bonevat_three.js"
#: bonevat-three's modules written beside THREE_JS under their own names: bonevat_three.js imports
#: ./bonevat-sockets.js (crowd.attach, boneMatrixAt), and bonevat-lod.js (LodCrowd) imports it too.
THREE_COMPANIONS = ("bonevat-sockets.js", "bonevat-lod.js")


def three_js(meta: dict) -> str:
    """The three.js module written beside a bake's shaders: bonevat-three (``bonevat/web``) as
    shipped, so a bake folder plays on its own. It carries no skinning math: it loads the bake's
    ``bonevat.glsl`` and splices it into three.js's materials (``meta`` is not needed)."""
    from bonevat.web import three_module_text

    return three_module_text()


BABYLON_JS = "bonevat_babylon.js"
#: fflate's browser build, beside bonevat_babylon.js: Babylon's EXR loader needs it for the ZIP
#: compression bonevat writes and would otherwise fetch it from a CDN.
FFLATE_JS = "fflate.js"


def emit_shaders(meta: dict, folder: str | Path) -> dict[str, str]:
    """Write every language's shader and the three.js and Babylon.js modules into ``folder``;
    returns {language: file name}."""
    out: dict[str, str] = {}
    if meta["mode"] not in BONE_MODES:
        return out  # the vertex-VAT baseline ships no skinning shaders
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for language, (_, name, _) in LANGUAGES.items():
        (folder / name).write_text(specialize(language, meta))
        out[language] = name
    (folder / THREE_JS).write_text(three_js(meta))
    out["threejs"] = THREE_JS
    from bonevat.web import babylon_module_text, fflate_text, three_companion_text

    for name in THREE_COMPANIONS:
        (folder / name).write_text(three_companion_text(name))
    (folder / BABYLON_JS).write_text(babylon_module_text())
    (folder / FFLATE_JS).write_text(fflate_text())
    out["babylon"] = BABYLON_JS
    return out
