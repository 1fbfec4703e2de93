"""Run one compute dispatch through wgpu-py, so that shipped shaders are executed in the tests.

``run_compute(code, entry, storage_in=..., storage_out=..., workgroups=...)`` uploads the inputs,
dispatches ``entry`` once and returns the output buffers as numpy arrays. ``code`` is WGSL text or a
SPIR-V binary (bytes, e.g. from :func:`bonevat.gpu.spirv.compile_glsl` / ``compile_hlsl``). wgpu is
imported on first use only; :func:`gpu_available` says whether an adapter can be had.

Binding layout
--------------
Everything lives in bind group 0 (``set = 0`` in GLSL, ``space0`` in HLSL), with numbers fixed by
position so that a WGSL, GLSL and HLSL version of a shader can all declare the same layout:

=============================  =====================================================================
binding 0                      uniform buffer: ``uniform`` (bytes, packed by the caller, std140 /
                               WGSL uniform layout; padded with zeros to a multiple of 16 bytes)
binding 1                      ``texture_2d<f32>`` (GLSL ``texture2D``, HLSL ``Texture2D<float4>``),
                               rgba16float if ``texture.dtype == float16`` else rgba32float; shape
                               (height, width, 4); read with integer loads only (``textureLoad`` /
                               ``texelFetch`` / ``.Load``): there is no sampler
binding 2 + i                  ``storage_in[i]``, read-only storage buffer (raw bytes of the array;
                               the caller packs std430-compatible data), i = 0 .. n_in - 1
binding 2 + n_in + j           output j, read-write storage buffer of ``storage_out[j] = (shape,
                               dtype)``, zero-initialised, j = 0 .. n_out - 1
=============================  =====================================================================

The numbers never shift: without a uniform, binding 0 is simply absent, and without a texture binding
1 is absent; inputs still start at 2 and outputs still follow the inputs. :func:`binding_numbers`
returns them. Every resource passed in is bound (the bind group layout is explicit, not derived from
the shader), so a shader may leave a binding unused; a binding the shader declares but the caller did
not pass is an error from wgpu (reported as :class:`GpuError`). Buffer sizes are padded up to a
multiple of 4 bytes (16 for the uniform), and outputs are read back truncated to their exact size.

The device is created once per process with WebGPU's default limits (8 storage buffers per stage,
64 KiB uniform buffers): what passes here also fits a browser.

Adapter choice
--------------
Vulkan (or Metal / D3D12) adapters are preferred over OpenGL, hardware over CPU. On a machine with
no GPU that is Mesa's lavapipe (``llvmpipe ... via Vulkan``, package ``mesa-vulkan-drivers``); the
``llvmpipe ... via OpenGL`` adapter that Mesa's EGL also offers is not used. wgpu-py's own overrides
still win: ``WGPU_BACKEND_TYPE=Vulkan`` forces a backend, ``WGPUPY_WGPU_ADAPTER_NAME=<substring>``
picks an adapter by its summary.

SPIR-V
------
wgpu-native does not hand SPIR-V to the driver as it is: naga parses it (its SPIR-V frontend),
validates it and writes it out again for the backend, so SPIR-V meets naga's limits, not the driver's.
Compile with :mod:`bonevat.gpu.spirv` (SPIR-V 1.0 by default, which is what naga reads correctly);
what to avoid in GLSL / HLSL is listed there. wgpu-native's raw path
(``wgpuDeviceCreateShaderModuleSpirV``, Rust wgpu's passthrough shaders) needs a native feature that
wgpu-py 0.32 does not expose (``WGPUNativeFeature_PassthroughShaders`` is commented out in its
``wgpu.h``, and the adapter lists no such feature), so it cannot be used from here.

Errors and cost
---------------
Bad arguments raise ``ValueError`` / ``TypeError`` before wgpu is touched; whatever wgpu rejects (a
shader that does not parse or validate, a binding the shader declares with another type or access
than the layout above, a missing entry point, a dispatch over 65535 groups) raises :class:`GpuError`
with wgpu's message and the list of bindings that were passed. On lavapipe the first call in a
process costs about 1.5 s (0.7 s for adapter and device, the rest LLVM's first pipeline); later
dispatches of a small shader take 3-70 ms, most of it compiling the pipeline. On a machine with no
desktop session Mesa's window-system probe would print "XDG_RUNTIME_DIR is invalid or not set" once
per adapter; :func:`quiet_headless` gives the process a private runtime folder first, so nothing
reaches stderr that the user needs to ignore.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence

import numpy as np

from bonevat.errors import BonevatError

__all__ = [
    "FIRST_STORAGE_BINDING",
    "TEXTURE_BINDING",
    "UNIFORM_BINDING",
    "GpuError",
    "binding_numbers",
    "gpu_available",
    "run_compute",
]

UNIFORM_BINDING = 0
TEXTURE_BINDING = 1
FIRST_STORAGE_BINDING = 2

_GOOD_BACKENDS = ("Vulkan", "Metal", "D3D12")
_HARDWARE = ("DiscreteGPU", "IntegratedGPU")


class GpuError(BonevatError):
    """No WebGPU adapter, or wgpu rejected a shader, pipeline or dispatch (its message included)."""


def binding_numbers(n_in: int, n_out: int) -> tuple[list[int], list[int]]:
    """The binding numbers of ``n_in`` storage inputs and ``n_out`` outputs: ``([2..], [2 + n_in..])``."""
    first_out = FIRST_STORAGE_BINDING + n_in
    return list(range(FIRST_STORAGE_BINDING, first_out)), list(range(first_out, first_out + n_out))


def _describe(adapter) -> str:
    info = adapter.info
    text = f"{info.get('device', '?')} / {info.get('description', '')}".rstrip(" /")
    return f"{text} [{info.get('backend_type', '?')}, {info.get('adapter_type', '?')}]"


def quiet_headless() -> None:
    """Give a headless process (no usable ``XDG_RUNTIME_DIR``) a private runtime folder before the
    Vulkan drivers load, so their window-system probes stay silent. Changes nothing otherwise."""
    current = os.environ.get("XDG_RUNTIME_DIR", "")
    if current and os.path.isdir(current) and os.access(current, os.W_OK):
        return
    import atexit
    import shutil
    import tempfile

    folder = tempfile.mkdtemp(prefix="bonevat-runtime-")  # created 0700, as the spec asks
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    os.environ["XDG_RUNTIME_DIR"] = folder


def _pick_adapter():
    quiet_headless()
    import wgpu

    if os.environ.get("WGPU_BACKEND_TYPE") or os.environ.get("WGPUPY_WGPU_ADAPTER_NAME"):
        return wgpu.gpu.request_adapter_sync(power_preference="high-performance")
    adapters = wgpu.gpu.enumerate_adapters_sync()
    if not adapters:
        return wgpu.gpu.request_adapter_sync(power_preference="high-performance")

    def rank(adapter) -> tuple[bool, bool]:
        info = adapter.info
        return info.get("backend_type") not in _GOOD_BACKENDS, info.get("adapter_type") not in _HARDWARE

    return min(adapters, key=rank)  # min() keeps wgpu's order among equals


@functools.cache
def _device():
    """(adapter, device), created once per process; raises :class:`GpuError` without an adapter."""
    try:
        import wgpu  # noqa: F401
    except ImportError as exc:
        raise GpuError(f"wgpu-py is not installed ({exc}); pip install wgpu") from exc
    try:
        adapter = _pick_adapter()
    except Exception as exc:  # wgpu raises RuntimeError / ValueError without an adapter
        raise GpuError(f"no WebGPU adapter: {exc}") from exc
    if adapter is None:
        raise GpuError("no WebGPU adapter (on a machine without a GPU: apt-get install mesa-vulkan-drivers)")
    try:
        device = adapter.request_device_sync(label="bonevat.gpu")
    except Exception as exc:
        raise GpuError(f"could not open a device on {_describe(adapter)}: {exc}") from exc
    return adapter, device


def device_and_adapter():
    """(adapter, device) shared by every GPU use in the process (see :func:`gpu_available`)."""
    return _device()


def compile_wgsl(code: str) -> None:
    """Compile and validate WGSL with wgpu's own compiler (naga); raises GpuError with its message."""
    _, device = _device()
    try:
        device.create_shader_module(code=code)
    except Exception as exc:
        raise GpuError(f"WGSL does not compile: {exc}") from exc


def gpu_available() -> tuple[bool, str]:
    """``(True, adapter description)`` if compute shaders can be run here, else ``(False, reason)``."""
    try:
        adapter, _ = _device()
    except GpuError as exc:
        return False, str(exc)
    return True, _describe(adapter)


def _padded(data: bytes, multiple: int) -> bytes:
    size = max(multiple, -(-len(data) // multiple) * multiple)
    return data + bytes(size - len(data))


def _kind(layout_entry: dict) -> str:
    if "texture" in layout_entry:
        return "texture"
    return {"uniform": "uniform", "read-only-storage": "read-only storage"}.get(
        layout_entry["buffer"]["type"], "read-write storage"
    )


def _shape(shape: int | Sequence[int]) -> tuple[int, ...]:
    return (int(shape),) if isinstance(shape, int | np.integer) else tuple(int(n) for n in shape)


def _workgroups(workgroups: int | Sequence[int]) -> tuple[int, int, int]:
    counts = (workgroups,) if isinstance(workgroups, int | np.integer) else tuple(workgroups)
    if not 1 <= len(counts) <= 3 or any(int(c) < 0 for c in counts):
        raise ValueError(f"workgroups must be 1 to 3 non-negative counts, got {workgroups!r}")
    return (*(int(c) for c in counts), *(1,) * (3 - len(counts)))


def run_compute(
    code: str | bytes,
    entry: str,
    *,
    storage_in: Sequence[np.ndarray],
    storage_out: Sequence[tuple[int | Sequence[int], np.dtype | type | str]],
    uniform: bytes | None = None,
    texture: np.ndarray | None = None,
    workgroups: int | Sequence[int],
) -> list[np.ndarray]:
    """Run one compute dispatch. ``code`` is WGSL text or a SPIR-V binary (bytes).

    Binding layout (group 0), fixed so that every shader language can declare it:
      binding 0: uniform buffer (if given)
      binding 1: ``texture_2d<f32>`` (rgba16float if ``texture.dtype == float16`` else rgba32float),
      shape (height, width, 4), read with textureLoad / texelFetch / Load: no sampler
      bindings 2 .. 2+n_in-1: read-only storage buffers, one per ``storage_in`` array (its raw bytes)
      bindings 2+n_in .. 2+n_in+n_out-1: read-write storage buffers for the outputs
    Absent uniform / texture leave their bindings out; the other numbers do not move.
    ``workgroups`` is the dispatch size: an int or up to three counts.

    Returns the output buffers read back as arrays of the given shapes and dtypes.
    Raises :class:`GpuError` when there is no adapter or wgpu rejects the shader or the pipeline.
    """
    counts = _workgroups(workgroups)
    outputs = [(_shape(shape), np.dtype(dtype)) for shape, dtype in storage_out]
    if texture is not None:
        texture = np.asarray(texture)
        if texture.ndim != 3 or texture.shape[2] != 4 or 0 in texture.shape:
            raise ValueError(f"texture must have shape (height, width, 4), got {texture.shape}")
    if isinstance(code, bytes | bytearray | memoryview):
        code = bytes(code)
        if len(code) % 4 or code[:4] != b"\x03\x02\x23\x07":
            raise ValueError("bytes code must be a little-endian SPIR-V binary (magic 0x07230203)")
    elif not isinstance(code, str):
        raise TypeError(f"code must be WGSL text or SPIR-V bytes, not {type(code).__name__}")

    import wgpu

    _, device = _device()
    usage = wgpu.BufferUsage
    layout_entries: list[dict] = []
    group_entries: list[dict] = []

    def add(binding: int, layout: dict, resource) -> None:
        layout_entries.append({"binding": binding, "visibility": wgpu.ShaderStage.COMPUTE, **layout})
        group_entries.append({"binding": binding, "resource": resource})

    def buffer_resource(buffer) -> dict:
        return {"buffer": buffer, "offset": 0, "size": buffer.size}

    if uniform is not None:
        buffer = device.create_buffer_with_data(data=_padded(bytes(uniform), 16), usage=usage.UNIFORM)
        add(UNIFORM_BINDING, {"buffer": {"type": "uniform"}}, buffer_resource(buffer))
    if texture is not None:
        fmt = "rgba16float" if texture.dtype == np.float16 else "rgba32float"
        pixels = np.ascontiguousarray(texture, dtype=np.float16 if fmt == "rgba16float" else np.float32)
        height, width = pixels.shape[:2]
        tex = device.create_texture(
            size=(width, height, 1),
            format=fmt,
            usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST,
        )
        device.queue.write_texture(
            {"texture": tex, "mip_level": 0, "origin": (0, 0, 0)},
            pixels.tobytes(),
            {"offset": 0, "bytes_per_row": width * 4 * pixels.itemsize, "rows_per_image": height},
            (width, height, 1),
        )
        layout = {"texture": {"sample_type": "unfilterable-float", "view_dimension": "2d"}}
        add(TEXTURE_BINDING, layout, tex.create_view())

    in_bindings, out_bindings = binding_numbers(len(storage_in), len(outputs))
    for binding, array in zip(in_bindings, storage_in, strict=True):
        data = _padded(np.ascontiguousarray(array).tobytes(), 4)
        buffer = device.create_buffer_with_data(data=data, usage=usage.STORAGE)
        add(binding, {"buffer": {"type": "read-only-storage"}}, buffer_resource(buffer))
    out_buffers = []
    for binding, (shape, dtype) in zip(out_bindings, outputs, strict=True):
        nbytes = math.prod(shape) * dtype.itemsize
        buffer = device.create_buffer(size=max(4, -(-nbytes // 4) * 4), usage=usage.STORAGE | usage.COPY_SRC)
        add(binding, {"buffer": {"type": "storage"}}, buffer_resource(buffer))
        out_buffers.append((buffer, nbytes))

    try:
        module = device.create_shader_module(label=f"bonevat:{entry}", code=code)
        group_layout = device.create_bind_group_layout(entries=layout_entries)
        pipeline = device.create_compute_pipeline(
            layout=device.create_pipeline_layout(bind_group_layouts=[group_layout]),
            compute={"module": module, "entry_point": entry},
        )
        bind_group = device.create_bind_group(layout=group_layout, entries=group_entries)
        encoder = device.create_command_encoder()
        compute_pass = encoder.begin_compute_pass()
        compute_pass.set_pipeline(pipeline)
        compute_pass.set_bind_group(0, bind_group)
        compute_pass.dispatch_workgroups(*counts)
        compute_pass.end()
        device.queue.submit([encoder.finish()])
        raw = [device.queue.read_buffer(buffer) for buffer, _ in out_buffers]
    except wgpu.GPUError as exc:
        kind = "SPIR-V" if isinstance(code, bytes) else "WGSL"
        bound = ", ".join(f"{e['binding']}: {_kind(e)}" for e in layout_entries) or "none"
        message = f"wgpu rejected {kind} compute entry {entry!r} (bindings passed: {bound}): {exc}"
        raise GpuError(message) from exc
    return [
        np.frombuffer(bytes(data)[:nbytes], dtype=dtype).reshape(shape).copy()
        for data, (_, nbytes), (shape, dtype) in zip(raw, out_buffers, outputs, strict=True)
    ]
