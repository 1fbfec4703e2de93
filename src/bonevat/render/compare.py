"""``bonevat preview --compare``: the rig, the bone VAT, and their difference, side by side.

Three panels of the same crowd at the same time: the reference (the source rig skinned on the CPU
in float64, drawn as static meshes), the bone VAT (the bake's own WGSL on the GPU, as in
``preview``), and the reference tinted by the distance between the two at each vertex (white at 0,
red at the verify tolerance, relative to each mesh's diagonal).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bonevat.anim.transforms import normal_matrix
from bonevat.combine import combine
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake
from bonevat.lod.authored import split_authored
from bonevat.output import source_path
from bonevat.render.preview import (
    PreviewOptions,
    Target,
    crowd,
    lit_pipeline,
    look_at_crowd,
    render,
    view_uniform,
)
from bonevat.sample import sample_deltas
from bonevat.verify import DEFAULT_TOLERANCE

STATIC_WGSL = """
struct View { view_proj: mat4x4<f32>, light: vec4<f32>, params: vec4<f32> }
@group(0) @binding(0) var<uniform> view: View;
struct Out { @builtin(position) p: vec4<f32>, @location(0) n: vec3<f32>, @location(1) c: vec3<f32> }
@vertex
fn vs_main(@location(0) p: vec3<f32>, @location(1) n: vec3<f32>, @location(2) c: vec3<f32>) -> Out {
    return Out(view.view_proj * vec4<f32>(p, 1.0), n, c);
}
@fragment
fn fs_main(in: Out) -> @location(0) vec4<f32> {
    let lambert = max(dot(normalize(in.n), normalize(view.light.xyz)), 0.0);
    return vec4<f32>(in.c * (view.light.w + (1.0 - view.light.w) * lambert), 1.0);
}
"""


def reference_crowd(folder, options: PreviewOptions, source: str | Path | None = None):
    """Per-instance rig positions and normals, and their distance from the decoder's, at options.time.

    → positions (N, V, 3), normals (N, V, 3), relative error (N, V), all float32
    """
    files = read_bake(folder)
    meta = files.meta
    paths = [source_path(folder, r) for r in meta.get("sources") or [meta["source"]]]
    if source is not None:
        paths[0] = Path(source)
    character = combine(paths, rebind=meta.get("rebind", False))
    character, _ = split_authored(character, single_source=len(paths) == 1)  # LOD 0, as baked
    offsets, playback = crowd(meta, options.count, options.seed)
    clips = {c.name: c for c in character.scene.clips}
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    bones = [bp.bones for m in character.meshes for bp in m.primitives]
    weights = [bp.weights for m in character.meshes for bp in m.primitives]
    width = max(b.shape[1] for b in bones)
    bones = np.concatenate([np.pad(b, ((0, 0), (0, width - b.shape[1]))) for b in bones])
    weights = np.concatenate([np.pad(w, ((0, 0), (0, width - w.shape[1]))) for w in weights])
    pos = np.concatenate([bp.positions for m in character.meshes for bp in m.primitives])
    nrm = np.concatenate(
        [
            bp.normals if bp.normals is not None else np.zeros_like(bp.positions)
            for m in character.meshes
            for bp in m.primitives
        ]
    )
    out_p, out_n, out_e = [], [], []
    for k in range(options.count):
        ci = int(playback[k, 0])
        cm = meta["clips"][ci]
        local = (options.time - playback[k, 1]) * playback[k, 2]
        # the wrap interval of an open clip has no rig pose: compare within the clip
        local = float(np.mod(local, cm["loop_period"])) if cm["loop_period"] > 0 else 0.0
        local = min(local, cm["duration"])
        clip = clips[cm["name"]]
        d = sample_deltas(character, clip, np.array([clip.start + local]))[0]
        m = np.sum(weights[:, :, None, None] * d[bones, :3, :], axis=1)
        p = np.einsum("vij,vj->vi", m[..., :3], pos) + m[..., 3]
        n = np.einsum("vij,vj->vi", normal_matrix(m[..., :3]), nrm)
        gpu, _ = evaluate(files, ci, local, loop=False)
        out_p.append(p + offsets[k, :3])
        out_n.append(n)
        out_e.append(np.linalg.norm(gpu - p, axis=1) / diag)
    return (
        np.stack(out_p).astype(np.float32),
        np.stack(out_n).astype(np.float32),
        np.stack(out_e).astype(np.float32),
        files,
        offsets,
    )


def render_compare(folder, options: PreviewOptions, source=None, tolerance: float = DEFAULT_TOLERANCE):
    """One frame: (height, 3 · width, 4) uint8, reference | bone VAT | error tint."""
    import wgpu

    from bonevat.gpu.compute import device_and_adapter
    from bonevat.render.preview import mesh_buffers

    positions, normals, errors, files, offsets = reference_crowd(folder, options, source)
    _, device = device_and_adapter()
    indices = mesh_buffers(files)["indices"]
    count, v = positions.shape[:2]
    base = np.array([0.7, 0.7, 0.7], np.float32)
    plain = np.broadcast_to(base, (count, v, 3))
    heat = np.clip(errors / tolerance, 0.0, 1.0)[..., None]
    tinted = (1.0 - heat) * np.array([1.0, 1.0, 1.0]) + heat * np.array([0.85, 0.1, 0.1])
    all_idx = (indices[None, :] + (np.arange(count) * v)[:, None]).astype(np.uint32).ravel()
    usage = wgpu.BufferUsage
    ubuf = device.create_buffer(size=96, usage=usage.UNIFORM | usage.COPY_DST)
    view_proj = look_at_crowd(files.meta, offsets, options.width / options.height)
    device.queue.write_buffer(ubuf, 0, view_uniform(view_proj, options.time))
    layout = device.create_bind_group_layout(
        entries=[
            {
                "binding": 0,
                "visibility": wgpu.ShaderStage.VERTEX | wgpu.ShaderStage.FRAGMENT,
                "buffer": {"type": "uniform"},
            }
        ]
    )
    group = device.create_bind_group(
        layout=layout, entries=[{"binding": 0, "resource": {"buffer": ubuf, "offset": 0, "size": 96}}]
    )
    module = device.create_shader_module(code=STATIC_WGSL)
    attr = [
        {
            "array_stride": 12,
            "step_mode": "vertex",
            "attributes": [{"format": "float32x3", "offset": 0, "shader_location": i}],
        }
        for i in range(3)
    ]
    pipeline = lit_pipeline(device, module, layout, attr)

    def static(colors):
        bufs = [
            device.create_buffer_with_data(
                data=np.ascontiguousarray(a, np.float32).tobytes(), usage=usage.VERTEX
            )
            for a in (positions, normals, colors)
        ]
        ibuf = device.create_buffer_with_data(data=all_idx.tobytes(), usage=usage.INDEX)

        def draw(rp):
            rp.set_pipeline(pipeline)
            rp.set_bind_group(0, group)
            for i, b in enumerate(bufs):
                rp.set_vertex_buffer(i, b)
            rp.set_index_buffer(ibuf, "uint32")
            rp.draw_indexed(len(all_idx), 1)

        return Target(device, options.width, options.height).render(draw)

    reference = static(plain)
    vat = render(folder, PreviewOptions(**{**options.__dict__, "frames": 1}))[0]
    return np.concatenate([reference, vat, static(tinted)], axis=1)
