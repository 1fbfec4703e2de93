"""``bonevat preview``: a crowd of instances of a bake, rendered headless through wgpu.

Each instance plays its own clip, start time and speed from instance data; the vertex stage is the
bake's own WGSL (``bonevat.shaders.specialize("wgsl", meta)``), not a copy. The camera frames the
crowd from the clips' bounds. On a machine with no GPU wgpu renders on Mesa's lavapipe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from bonevat.encode.layout import BONE_MODES
from bonevat.errors import InputError
from bonevat.io.bake_reader import BakeFiles, read_bake
from bonevat.render import lods
from bonevat.shaders import specialize

COLOR_FORMAT = "rgba8unorm-srgb"
DEPTH_FORMAT = "depth32float"


@dataclass(frozen=True)
class PreviewOptions:
    """count : instances on a square grid; time : scene seconds of the (first) frame;
    frames, fps : an animation of that many frames; seed : the instances' clips and timing."""

    count: int = 400
    width: int = 1280
    height: int = 720
    time: float = 0.0
    frames: int = 1
    fps: float = 15.0
    seed: int = 0
    #: (clip A, clip B, fade start, fade length): every instance plays A, then fades into B
    fade: tuple[str, str, float, float] | None = None
    #: the fade's blend: "joint" (the pose pass, bv_skin_pose), "mesh" (bv_skin_blend), or None:
    #: joint where the bake has the skeleton it needs (bones[].bind, parent), else mesh
    fade_space: str | None = None
    #: mesh LOD every instance draws (0: the bake's GLB), or "auto": each instance's level picked
    #: from its distance to the camera and the bake's switch distances (bonevat.render.lods)
    lod: int | str = 0


#: The preview camera's vertical field of view, degrees.
FOV_DEGREES = 40.0


def preview_wgsl(meta: dict, joint: bool = False) -> str:
    """The preview module: the bake's WGSL library followed by the preview's own stages; ``joint``:
    the library with bv_skin_pose and the preview's vs_pose stage (the pose rows at binding 2)."""
    own = resources.files("bonevat.render").joinpath("preview.wgsl").read_text()
    if walks(meta):
        own += "\n" + resources.files("bonevat.render").joinpath("preview_root.wgsl").read_text()
    if joint:
        own += "\n" + resources.files("bonevat.render").joinpath("preview_pose.wgsl").read_text()
    return specialize("wgsl", meta, joint="draw" if joint else None) + "\n" + own


def crowd(meta: dict, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Instance data: offsets (N, 4) float32 (grid origin xyz, tint) and playback (N, 4) float32
    (clip, start, speed, loop). Clips cycle over the instances; start and speed vary by ``seed``."""
    rng = np.random.default_rng(seed)
    lo = np.min([c["bounds"]["min"] for c in meta["clips"]], axis=0)
    hi = np.max([c["bounds"]["max"] for c in meta["clips"]], axis=0)
    spacing = 1.25 * max(hi[0] - lo[0], hi[2] - lo[2], 1e-6)
    side = math.ceil(math.sqrt(count))
    i = np.arange(count)
    gx, gz = i % side - (side - 1) / 2, i // side - (side - 1) / 2
    offsets = np.stack([gx * spacing, np.zeros(count), gz * spacing, i % 4], axis=1).astype(np.float32)
    clips = len(meta["clips"])
    periods = np.array([max(c["loop_period"], 1e-6) for c in meta["clips"]])
    clip = i % clips
    playback = np.stack(
        [clip, -rng.uniform(0, 1, count) * periods[clip], rng.uniform(0.8, 1.2, count), np.ones(count)],
        axis=1,
    ).astype(np.float32)
    return offsets, playback


def look_at_crowd(
    meta: dict, offsets: np.ndarray, aspect: float, fov_deg: float = FOV_DEGREES, enclose: bool = False
) -> np.ndarray:
    """(4, 4) view-projection (row-major, column vectors) framing every instance's clip bounds
    (``enclose``: the whole bounding sphere inside the view, for a crowd spread in depth)."""
    return crowd_camera(meta, offsets, aspect, fov_deg, enclose)[1]


def crowd_camera(
    meta: dict, offsets: np.ndarray, aspect: float, fov_deg: float = FOV_DEGREES, enclose: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(eye (3,), view-projection) of :func:`look_at_crowd`."""
    lo = np.min([c["bounds"]["min"] for c in meta["clips"]], axis=0) + offsets[:, :3].min(axis=0)
    hi = np.max([c["bounds"]["max"] for c in meta["clips"]], axis=0) + offsets[:, :3].max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)
    fov = math.radians(fov_deg)
    # the bounding sphere seen from 30° above the horizon; a crowd is flat, so 0.8 of it fills the view
    fit = 0.8 * radius / math.tan(fov / 2) / min(1.0, aspect)
    if enclose:  # the sphere inside the cone of half-angle fov / 2
        fit = radius / math.sin(fov / 2) / min(1.0, aspect)
    eye = center + fit * np.array([0.0, 0.55, 1.0]) / np.linalg.norm([0.0, 0.55, 1.0])
    f = (center - eye) / np.linalg.norm(center - eye)
    s = np.cross(f, [0.0, 1.0, 0.0])
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    near, far = max(fit - 2 * radius, fit * 0.01), fit + 2 * radius
    t = 1.0 / math.tan(fov / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = t / aspect, t
    proj[2, 2], proj[2, 3] = far / (near - far), near * far / (near - far)  # depth in [0, 1]
    proj[3, 2] = -1.0
    return eye, proj @ view


def mesh_buffers(files: BakeFiles) -> dict[str, np.ndarray]:
    """Every encoded mesh in one vertex and one index array, attributes as the GPU reads them."""
    cols = {k: [] for k in ("position", "normal", "color", "uv1", "uv2")}
    indices, base = [], 0
    for _, prims in files.meshes:
        for p in prims:
            v = len(p.positions)
            cols["position"].append(p.positions)
            cols["normal"].append(p.normals if p.normals is not None else np.zeros((v, 3), np.float32))
            cols["color"].append(p.color)
            cols["uv1"].append(p.uv1.astype(np.float16))  # engines store UVs as half floats
            cols["uv2"].append((p.uv2 if p.uv2 is not None else np.zeros((v, 2))).astype(np.float16))
            idx = p.indices if p.indices is not None else np.arange(v - v % 3)
            indices.append(idx.astype(np.uint32) + base)
            base += v
    out = {k: np.ascontiguousarray(np.concatenate(v)) for k, v in cols.items()}
    out["indices"] = np.ascontiguousarray(np.concatenate(indices))
    return out


VERTEX_LAYOUT = [
    ("position", "float32x3"),
    ("normal", "float32x3"),
    ("color", "unorm8x4"),
    ("uv1", "float16x2"),
    ("uv2", "float16x2"),
]


def render(folder: str | Path, options: PreviewOptions = PreviewOptions(), progress=None) -> list[np.ndarray]:
    """Render ``options.frames`` frames of the crowd → list of (height, width, 4) uint8 images."""
    import wgpu

    from bonevat.gpu.compute import device_and_adapter

    files = read_bake(folder)
    meta = files.meta
    if meta["mode"] not in BONE_MODES:
        raise InputError(folder, f"mode '{meta['mode']}' has no preview", "preview a bone-VAT bake")
    lods.check_level(files, options.lod)
    _, device = device_and_adapter()
    offsets, playback = crowd(meta, options.count, options.seed)
    instances = (
        [offsets, playback] if options.fade is None else [offsets, *fade_crowd(meta, playback, options.fade)]
    )
    usage = wgpu.BufferUsage

    def buffer(array, use):
        return device.create_buffer_with_data(data=np.ascontiguousarray(array).tobytes(), usage=use)

    # the instances in level order, one instanced draw per mesh LOD (bonevat.render.lods)
    eye, _ = crowd_camera(meta, offsets, options.width / options.height)
    levels = lods.instance_levels(meta, offsets, eye, options.lod, options.height, FOV_DEGREES)
    order, runs = lods.draw_runs(levels)
    meshes = {level: mesh_buffers(lods.lod_files(files, level)) for level, _, _ in runs}
    mesh = meshes[runs[0][0]]
    geometry = {
        level: (
            [buffer(m[name], usage.VERTEX) for name, _ in VERTEX_LAYOUT],
            buffer(m["indices"], usage.INDEX),
        )
        for level, m in meshes.items()
    }
    inst = buffer(np.concatenate(instances, axis=1)[order], usage.VERTEX)
    image = files.texture.image.astype(np.float16 if meta["precision"] == "half" else np.float32)
    fmt = "rgba16float" if image.dtype == np.float16 else "rgba32float"
    tex = device.create_texture(
        size=(image.shape[1], image.shape[0], 1),
        format=fmt,
        usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST,
    )
    device.queue.write_texture(
        {"texture": tex, "mip_level": 0, "origin": (0, 0, 0)},
        image.tobytes(),
        {"offset": 0, "bytes_per_row": image.shape[1] * 4 * image.itemsize, "rows_per_image": image.shape[0]},
        (image.shape[1], image.shape[0], 1),
    )
    ubuf = device.create_buffer(size=96, usage=usage.UNIFORM | usage.COPY_DST)
    layout = device.create_bind_group_layout(
        entries=[
            {
                "binding": 0,
                "visibility": wgpu.ShaderStage.VERTEX | wgpu.ShaderStage.FRAGMENT,
                "buffer": {"type": "uniform"},
            },
            {
                "binding": 1,
                "visibility": wgpu.ShaderStage.VERTEX,
                "texture": {"sample_type": "unfilterable-float", "view_dimension": "2d"},
            },
        ]
    )
    group = device.create_bind_group(
        layout=layout,
        entries=[
            {"binding": 0, "resource": {"buffer": ubuf, "offset": 0, "size": 96}},
            {"binding": 1, "resource": tex.create_view()},
        ],
    )
    module = device.create_shader_module(code=preview_wgsl(meta))
    buffers = crowd_vertex_buffers(mesh)
    if options.fade is not None:
        buffers = fade_vertex_buffers(buffers)
    entry = "vs_main" if options.fade is None else "vs_fade"
    if options.fade is None and walks(meta):
        entry = "vs_walk"
    pipeline = lit_pipeline(device, module, layout, buffers, entry)
    pose = None
    if options.fade is not None and fade_space(meta, options.fade_space) == "joint":
        pose = PosePass(device, meta, files.texture.layout.texels_per_bone, tex, ubuf, buffers, len(offsets))
        fades = instances[2][order]
        sorted_playback = instances[1][order]
    target = Target(device, options.width, options.height)
    framed = offsets
    if entry == "vs_walk":  # frame where the walkers are at the first and the last frame
        times = (options.time, options.time + (options.frames - 1) / options.fps)
        framed = np.concatenate([offsets] + [walk_offsets(files, offsets, playback, t) for t in times])
    view_proj = look_at_crowd(meta, framed, options.width / options.height, enclose=entry == "vs_walk")
    frames = []
    for k in range(options.frames):
        device.queue.write_buffer(ubuf, 0, view_uniform(view_proj, options.time + k / options.fps))

        use, use_group = pipeline, group
        if pose is not None:
            scene_time = options.time + k / options.fps
            if pose.run(sorted_playback, fades, scene_time):  # only while the instances fade
                use, use_group = pose.pipeline, pose.group

        def draw(rp, use=use, use_group=use_group):
            rp.set_pipeline(use)
            rp.set_bind_group(0, use_group)
            for level, first, count in runs:
                vbufs, ibuf = geometry[level]
                for i, vb in enumerate(vbufs):
                    rp.set_vertex_buffer(i, vb)
                rp.set_vertex_buffer(len(vbufs), inst)
                rp.set_index_buffer(ibuf, "uint32")
                rp.draw_indexed(len(meshes[level]["indices"]), count, 0, 0, first)

        frames.append(target.render(draw))
        if progress:
            progress(1)
    return frames


def _layout(mesh: dict[str, np.ndarray]) -> list[tuple[str, str]]:
    """VERTEX_LAYOUT with the colour format of this mesh's weights (UNORM8 or UNORM16)."""
    wide = mesh["color"].dtype == np.uint16
    return [(n, "unorm16x4" if n == "color" and wide else f) for n, f in VERTEX_LAYOUT]


def crowd_vertex_buffers(mesh: dict[str, np.ndarray]) -> list[dict]:
    """Vertex buffer layouts of :data:`VERTEX_LAYOUT` (locations 0-4), then the instance buffer:
    offset and playback, two vec4 at locations 5 and 6."""
    buffers = [
        {
            "array_stride": mesh[name].dtype.itemsize * mesh[name].shape[1],
            "step_mode": "vertex",
            "attributes": [{"format": fmt, "offset": 0, "shader_location": i}],
        }
        for i, (name, fmt) in enumerate(_layout(mesh))
    ]
    buffers.append(
        {
            "array_stride": 32,
            "step_mode": "instance",
            "attributes": [
                {"format": "float32x4", "offset": 0, "shader_location": 5},
                {"format": "float32x4", "offset": 16, "shader_location": 6},
            ],
        }
    )
    return buffers


def lit_pipeline(device, module, bind_group_layout, buffers, vertex_entry: str = "vs_main"):
    """A render pipeline onto :class:`Target`: ``vs_main`` / ``fs_main``, triangles, depth test."""
    return device.create_render_pipeline(
        layout=device.create_pipeline_layout(bind_group_layouts=[bind_group_layout]),
        vertex={"module": module, "entry_point": vertex_entry, "buffers": buffers},
        fragment={"module": module, "entry_point": "fs_main", "targets": [{"format": COLOR_FORMAT}]},
        primitive={"topology": "triangle-list", "cull_mode": "none"},
        depth_stencil={"format": DEPTH_FORMAT, "depth_write_enabled": True, "depth_compare": "less"},
    )


def view_uniform(view_proj: np.ndarray, t: float) -> bytes:
    """The View uniform of the preview's shaders: matrix (column-major, as WGSL reads it), light, time."""
    uniform = np.zeros(24, np.float32)
    uniform[:16] = view_proj.T.ravel()
    uniform[16:20] = [0.4, 0.9, 0.5, 0.25]  # direction to the light, ambient share
    uniform[20] = t
    return uniform.tobytes()


class Target:
    """An offscreen colour + depth target that renders one frame and reads it back."""

    def __init__(self, device, width: int, height: int):
        import wgpu

        self.device, self.size = device, (width, height, 1)
        usage = wgpu.TextureUsage
        self.color = device.create_texture(
            size=self.size, format=COLOR_FORMAT, usage=usage.RENDER_ATTACHMENT | usage.COPY_SRC
        )
        self.depth = device.create_texture(size=self.size, format=DEPTH_FORMAT, usage=usage.RENDER_ATTACHMENT)

    def submit(self, draw) -> None:
        """Clear, call ``draw(render_pass)`` and submit, without waiting for the result."""
        encoder = self.device.create_command_encoder()
        rp = encoder.begin_render_pass(
            color_attachments=[
                {
                    "view": self.color.create_view(),
                    "load_op": "clear",
                    "store_op": "store",
                    "clear_value": (0.93, 0.94, 0.96, 1.0),
                }
            ],
            depth_stencil_attachment={
                "view": self.depth.create_view(),
                "depth_load_op": "clear",
                "depth_store_op": "store",
                "depth_clear_value": 1.0,
            },
        )
        draw(rp)
        rp.end()
        self.device.queue.submit([encoder.finish()])

    def render(self, draw) -> np.ndarray:
        """:meth:`submit`, then read back → (height, width, 4) uint8."""
        self.submit(draw)
        width, height, _ = self.size
        data = self.device.queue.read_texture(
            {"texture": self.color, "mip_level": 0, "origin": (0, 0, 0)},
            {"offset": 0, "bytes_per_row": width * 4},
            self.size,
        )
        return np.frombuffer(data, np.uint8).reshape(height, width, 4).copy()


def save(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """PNG for one frame, animated GIF for several (Pillow)."""
    from PIL import Image

    path = Path(path)
    images = [Image.fromarray(f[..., :3]) for f in frames]
    if path.suffix.lower() == ".gif":
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    elif len(images) == 1 and path.suffix.lower() == ".png":
        images[0].save(path)
    else:
        raise InputError(path, "unsupported output", "write one frame to .png or several to .gif")
    return path


# --- crossfade ---


def fade_crowd(meta: dict, playback: np.ndarray, fade: tuple[str, str, float, float]):
    """Playback (N, 4) with every instance on clip A (start and speed kept), and its fade (N, 4)
    float32: clip B, B's start (the instance's own), fade start and length in scene seconds."""
    names = [c["name"] for c in meta["clips"]]
    for name in fade[:2]:
        if name not in names:
            raise InputError("--fade", f"the bake has no clip '{name}'", f"clips are: {', '.join(names)}")
    if meta["mode"] not in BONE_MODES:
        raise InputError("--fade", f"mode '{meta['mode']}' has no bones to cross-fade")
    playback = playback.copy()
    playback[:, 0] = names.index(fade[0])
    out = np.empty_like(playback)
    out[:, 0] = names.index(fade[1])
    out[:, 1] = playback[:, 1]
    out[:, 2] = fade[2]
    out[:, 3] = fade[3]
    return playback, out


def fade_space(meta: dict, asked: str | None) -> str:
    """The blend a --fade uses: ``asked`` ("joint" or "mesh"), or joint where the bake has the
    skeleton the pose pass needs (bones[].bind and parent), else mesh. Raises InputError when joint
    is asked of a bake without it."""
    from bonevat.decode import joint_skeleton

    if asked not in (None, "joint", "mesh"):
        raise InputError("--fade-space", f"unknown space '{asked}'", "use joint or mesh")
    if asked == "mesh":
        return "mesh"
    try:
        joint_skeleton(meta)
    except ValueError as exc:
        if asked == "joint":
            raise InputError("--fade-space", str(exc)) from None
        return "mesh"
    return "joint"


def fade_slots(playback: np.ndarray, fade: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose pass's fade parameters (N, 2, 4) float32 of every instance at scene time t —
    (clip A, its clip time, clip B, its clip time), (w, loop, 0, 0), the weight ramping as vs_fade
    ramps it — and which instances are mid-fade (0 < w < 1), (N,) bool."""
    w = np.clip((t - fade[:, 2]) / np.maximum(fade[:, 3], 1e-6), 0.0, 1.0)
    slots = np.zeros((len(playback), 2, 4), np.float32)
    slots[:, 0, 0] = playback[:, 0]
    slots[:, 0, 1] = (t - playback[:, 1]) * playback[:, 2]
    slots[:, 0, 2] = fade[:, 0]
    slots[:, 0, 3] = (t - fade[:, 1]) * playback[:, 2]
    slots[:, 1, 0] = w
    slots[:, 1, 1] = playback[:, 3]
    return slots, (w > 0.0) & (w < 1.0)


class PosePass:
    """The joint-space fade of the preview: bv_pose_pass (the bake's WGSL pass, bindings 1-4) for
    the fading instances, slot = instance index in the drawn order, then the vs_pose pipeline that
    reads the rows (bindings 0 view, 1 bone texture, 2 pose rows)."""

    def __init__(self, device, meta: dict, texels_per_bone: int, tex, ubuf, buffers, count: int):
        import wgpu

        from bonevat.decode import joint_skeleton, skeleton_table

        self.device, self.count, self.joints = device, count, len(meta["bones"])
        usage = wgpu.BufferUsage
        table = skeleton_table(joint_skeleton(meta))
        self.table = device.create_buffer_with_data(data=table.tobytes(), usage=usage.STORAGE)
        self.fades = device.create_buffer(size=count * 32, usage=usage.STORAGE | usage.COPY_DST)
        rows = device.create_buffer(size=count * self.joints * texels_per_bone * 16, usage=usage.STORAGE)
        compute = wgpu.ShaderStage.COMPUTE
        storage = [
            (2, "read-only-storage", self.table),
            (3, "read-only-storage", self.fades),
            (4, "storage", rows),
        ]
        pass_layout = device.create_bind_group_layout(
            entries=[
                {"binding": 1, "visibility": compute, "texture": {"sample_type": "unfilterable-float"}},
                *({"binding": b, "visibility": compute, "buffer": {"type": t}} for b, t, _ in storage),
            ]
        )
        self.pass_group = device.create_bind_group(
            layout=pass_layout,
            entries=[
                {"binding": 1, "resource": tex.create_view()},
                *(
                    {"binding": b, "resource": {"buffer": buf, "offset": 0, "size": buf.size}}
                    for b, _, buf in storage
                ),
            ],
        )
        self.compute = device.create_compute_pipeline(
            layout=device.create_pipeline_layout(bind_group_layouts=[pass_layout]),
            compute={
                "module": device.create_shader_module(code=specialize("wgsl", meta, joint="pass")),
                "entry_point": "bv_pose_pass",
            },
        )
        visible = wgpu.ShaderStage.VERTEX | wgpu.ShaderStage.FRAGMENT
        layout = device.create_bind_group_layout(
            entries=[
                {"binding": 0, "visibility": visible, "buffer": {"type": "uniform"}},
                {
                    "binding": 1,
                    "visibility": wgpu.ShaderStage.VERTEX,
                    "texture": {"sample_type": "unfilterable-float", "view_dimension": "2d"},
                },
                {
                    "binding": 2,
                    "visibility": wgpu.ShaderStage.VERTEX,
                    "buffer": {"type": "read-only-storage"},
                },
            ]
        )
        self.group = device.create_bind_group(
            layout=layout,
            entries=[
                {"binding": 0, "resource": {"buffer": ubuf, "offset": 0, "size": 96}},
                {"binding": 1, "resource": tex.create_view()},
                {"binding": 2, "resource": {"buffer": rows, "offset": 0, "size": rows.size}},
            ],
        )
        module = device.create_shader_module(code=preview_wgsl(meta, joint=True))
        self.pipeline = lit_pipeline(device, module, layout, buffers, "vs_pose")

    def run(self, playback: np.ndarray, fade: np.ndarray, t: float) -> bool:
        """Write every instance's fade at scene time t and dispatch the pass; False (and nothing
        dispatched) when no instance is mid-fade, the draw then being vs_fade's bv_skin of A or B."""
        slots, fading = fade_slots(playback, fade, t)
        if not fading.any():
            return False
        self.device.queue.write_buffer(self.fades, 0, slots.tobytes())
        encoder = self.device.create_command_encoder()
        cp = encoder.begin_compute_pass()
        cp.set_pipeline(self.compute)
        cp.set_bind_group(0, self.pass_group)
        cp.dispatch_workgroups(-(-self.count * self.joints // 64))
        cp.end()
        self.device.queue.submit([encoder.finish()])
        return True


def fade_vertex_buffers(buffers: list[dict]) -> list[dict]:
    """:func:`crowd_vertex_buffers` with the fade vec4 at location 7 of the instance buffer."""
    inst = dict(buffers[-1])
    inst["array_stride"] = 48
    inst["attributes"] = [*inst["attributes"], {"format": "float32x4", "offset": 32, "shader_location": 7}]
    return [*buffers[:-1], inst]


# --- rootpreview ---


def walks(meta: dict) -> bool:
    """Whether the preview walks the instances: the bake holds extracted root motion."""
    return (meta.get("root_motion") or {}).get("mode") == "extract"


def walk_offsets(files: BakeFiles, offsets: np.ndarray, playback: np.ndarray, t: float) -> np.ndarray:
    """Offsets (N, 4) moved by each instance's root motion at scene time t (the decoder's curve and
    loops, as ``vs_walk`` computes them): where the walkers' origins are, for framing the camera."""
    from bonevat.decode import root_compose, root_loops, root_motion

    slot = files.meta["root_motion"]["slot"]
    out = offsets.copy()
    for i, (clip, start, speed, loop) in enumerate(playback):
        ci, local = int(clip), (t - float(start)) * float(speed)
        disp = files.meta["clips"][ci]["root_motion"]["displacement"]
        m = root_motion(files.texture, slot, disp, ci, local, bool(loop > 0.5)).astype(np.float64)
        rows = files.texture.clips[ci]
        if loop > 0.5 and rows.frames > 1 and rows.period > 0.0:
            m = root_compose(root_loops(disp, max(int(np.floor(local / rows.period)), 0)), m)
        out[i, 0] += m[0]
        out[i, 2] += m[1]
    return out
