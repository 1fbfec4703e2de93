"""The preview's own WGSL vertex functions, run for one instance on lavapipe.

The preview tests (plain, mesh LOD, root motion, mesh- and joint-space fades) each read back what one
of ``bonevat.render.preview``'s vertex functions gives for every vertex of one instance, through a
compute pass that feeds it the preview's vertex buffers, and compare that with the decoder. This
module holds that probe once: the WGSL entry point around a vertex-function call, the vertex inputs
in the order the probe binds them, and the dispatch.
"""

from __future__ import annotations

import numpy as np

INPUTS = ("p_pos", "p_nrm", "p_col", "p_uv", "p_inst")


def probe_wgsl(world_call: str, *, first_binding: int = 2) -> str:
    """A ``probe`` compute entry writing ``world_call``'s position for vertex ``v`` of the instance.

    ``world_call`` is a WGSL expression over ``v`` (a ``VertexIn``) and the instance rows ``p_inst``,
    e.g. ``preview_world(v, view.params.x)``. The storage buffers start at ``first_binding`` (after
    the preview's uniform and bone texture; one later when a pose buffer is bound first).
    """
    lines = [
        f"@group(0) @binding({first_binding + k}) var<storage, read> {name}: array<vec4<f32>>;"
        for k, name in enumerate(INPUTS)
    ]
    out = first_binding + len(INPUTS)
    lines.append(f"@group(0) @binding({out}) var<storage, read_write> p_out: array<vec4<f32>>;")
    return (
        "\n"
        + "\n".join(lines)
        + f"""

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) gid: vec3<u32>) {{
    let i = gid.x;
    if (i >= arrayLength(&p_pos)) {{
        return;
    }}
    let v = VertexIn(p_pos[i].xyz, p_nrm[i].xyz, p_col[i], p_uv[i].xy, p_uv[i].zw, p_inst[0], p_inst[1]);
    p_out[i] = vec4<f32>({world_call}.position, 1.0);
}}
"""
    )


def probe_inputs(mesh: dict, instance_rows) -> list[np.ndarray]:
    """The preview's vertex buffers (``mesh_buffers``) and one instance's rows, as the probe binds them."""
    count = len(mesh["position"])
    pad = np.zeros((count, 1), np.float32)
    color = mesh["color"].astype(np.float32) / np.float32(np.iinfo(mesh["color"].dtype).max)
    return [
        np.hstack([mesh["position"], pad + 1]),
        np.hstack([mesh["normal"], pad]),
        color,
        np.hstack([mesh["uv1"], mesh["uv2"]]).astype(np.float32),
        np.stack(list(instance_rows)),
    ]


def bake_texture(files) -> np.ndarray:
    """The bone texture as the preview uploads it: half or float per the bake."""
    return files.texture.image.astype(np.float16 if files.meta["precision"] == "half" else np.float32)


def run_probe(wgsl: str, inputs, *, scene_time: float = 0.0, texture, before=()) -> np.ndarray:
    """Dispatch ``wgsl`` (the preview's shader plus a ``probe_wgsl``) over the vertices: (count, 3).

    ``before`` are storage buffers bound ahead of the vertex inputs (a pose pass's rows).
    """
    from bonevat.gpu.compute import run_compute

    count = len(inputs[0])
    uniform = np.zeros(24, np.float32)
    uniform[20] = scene_time
    (got,) = run_compute(
        wgsl,
        "probe",
        storage_in=[*before, *inputs],
        storage_out=[((count, 4), np.float32)],
        uniform=uniform.tobytes(),
        texture=texture,
        workgroups=-(-count // 64),
    )
    return got[:, :3]
