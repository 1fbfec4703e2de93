"""Compile GLSL and HLSL to SPIR-V with glslang, and measure SPIR-V with SPIRV-Tools.

Needs ``glslangValidator`` (Debian: glslang-tools) and, for :func:`optimize_spirv` and
:func:`spirv_instruction_count` with ``optimize=True``, ``spirv-opt`` (spirv-tools); both are looked
up on PATH when called.

SPIR-V that wgpu can run
------------------------
The SPIR-V is executed through wgpu (:mod:`bonevat.gpu.compute`), whose translator naga re-reads it;
the target is therefore SPIR-V 1.0 (``--target-env vulkan1.0``) unless ``target_env`` says otherwise.
What naga's SPIR-V frontend (in wgpu-native 27, wgpu-py 0.32) made of glslang 12's output on lavapipe:

* ``vulkan1.1`` (SPIR-V 1.3), GLSL: buffers go to the ``StorageBuffer`` storage class and naga drops
  glslang's per-member ``NonWritable``, so a ``readonly buffer`` becomes read-write and the pipeline
  fails: "Storage class Storage { access: StorageAccess(LOAD) } doesn't match the shader
  Storage { access: StorageAccess(LOAD | STORE) }" (gfx-rs/wgpu#4916, open). At ``vulkan1.0``
  glslang writes ``Uniform`` + ``BufferBlock`` and naga keeps the buffer read-only. HLSL through
  glslang writes ``BufferBlock`` at every target and works at ``vulkan1.1``.
* ``vulkan1.2`` (SPIR-V 1.5): copying a struct out of a buffer (``Vert v = verts[i];``) becomes
  ``OpCopyLogical``: "unsupported instruction CopyLogical at Function" (GLSL and HLSL); HLSL's
  ``BufferBlock`` is not even valid SPIR-V 1.5 there (spirv-opt refuses it).
* ``vulkan1.3`` (SPIR-V 1.6): the workgroup size is declared with ``OpExecutionModeId``:
  "unsupported instruction ExecutionModeId at EntryPoint".

Shader authors must avoid, in either language:

* combined image-samplers: GLSL ``sampler2D`` fails to parse ("invalid id %18"). Declare
  ``uniform texture2D`` and read it with ``texelFetch`` under
  ``#extension GL_EXT_samplerless_texture_functions : require``; HLSL ``Texture2D<float4>`` +
  ``.Load(int3(x, y, 0))`` is fine.
* specialization constants in constant expressions (``layout(constant_id = 0) const uint K``,
  ``[[vk::constant_id(0)]]``, then ``K * 1000u``): "unsupported instruction SpecConstantOp at Type";
  ``local_size_x_id``: "Initializer must be a const-expression". Use ``defines`` instead (a spec
  constant read only at run time works, with its default value: the harness sets no overrides).
* push constants: "Capability Capabilities(IMMEDIATES) is not supported" (WebGPU has none).
* debug info (``glslangValidator -g``, ``OpLine``): "unsupported instruction Line at Type"; these
  functions never pass ``-g``.

Checked to work: row_major and column_major matrices in uniform and storage buffers (naga honours
``RowMajor`` / ``MatrixStride``), structs in storage buffers, functions with ``out`` parameters,
constant arrays, loops with ``continue``, ``switch``, ``groupshared`` / ``shared`` memory with
barriers, ``unpackHalf2x16`` / ``f16tof32``, ``unpackUnorm4x8``, bit counting, ``textureSize`` /
``GetDimensions``, ``arrayLength`` / ``GetDimensions`` on buffers, and ``spirv-opt -O`` output.

Bindings: declare ``set = 0`` explicitly in GLSL. In HLSL, ``register(bN)`` / ``register(tN)`` /
``register(uN)`` become binding N of set 0 (``spaceM`` = set M) as they are, so ``register(b0)``
(uniform), ``register(t1)`` (texture), ``register(t2)``... (inputs), ``register(uK)`` (outputs) match
the harness's layout; ``[[vk::binding(N, 0)]]`` works as well. glslang lays out cbuffers with HLSL
packing (a float2 after a float sits at offset 4, where WGSL and std140 put it at 8): keep uniform
members 16-byte aligned, or at least vectors on their own alignment, so all languages agree.

The entry point keeps its name in the SPIR-V: ``main`` for GLSL, ``entry`` for HLSL.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

from bonevat.errors import BonevatError

__all__ = [
    "DEFAULT_TARGET_ENV",
    "ShaderCompileError",
    "compile_glsl",
    "compile_hlsl",
    "glslang_available",
    "optimize_spirv",
    "spirv_instruction_count",
]

DEFAULT_TARGET_ENV = "vulkan1.0"
SPIRV_MAGIC = 0x07230203
_PACKAGES = {"glslangValidator": "glslang-tools", "spirv-opt": "spirv-tools"}
_OP_FUNCTION, _OP_FUNCTION_END = 54, 56
_STAGES = ("vert", "tesc", "tese", "geom", "frag", "comp")


class ShaderCompileError(BonevatError):
    """glslang or spirv-opt rejected a shader; the message carries the tool's own diagnostics."""


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise ShaderCompileError(f"{name} not found on PATH (Debian: apt-get install {_PACKAGES[name]})")
    return path


def glslang_available() -> tuple[bool, str]:
    """``(True, glslang version line)`` if ``glslangValidator`` runs here, else ``(False, reason)``."""
    path = shutil.which("glslangValidator")
    if path is None:
        return False, "glslangValidator not found on PATH (Debian package glslang-tools)"
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:
        return False, f"{path} --version failed: {exc}"
    if out.returncode != 0:
        return False, f"{path} --version exited {out.returncode}: {(out.stdout + out.stderr).strip()}"
    first = (out.stdout.strip().splitlines() or ["glslangValidator"])[0]
    return True, f"{first} ({path})"


def _define_flags(defines: dict | None) -> list[str]:
    flags = []
    for name, value in (defines or {}).items():
        if not str(name).isidentifier():
            raise ValueError(f"define name {name!r} is not an identifier")
        if value is None or value is True:
            flags.append(f"-D{name}")
        else:
            flags.append(f"-D{name}={int(value) if isinstance(value, bool) else value}")
    return flags


def _compile(source: str, suffix: str, stage: str, extra: list[str], target_env: str, what: str) -> bytes:
    if stage not in _STAGES:
        raise ValueError(f"stage must be one of {_STAGES}, got {stage!r}")
    glslang = _tool("glslangValidator")
    with tempfile.TemporaryDirectory(prefix="bonevat-glslang-") as tmp:
        src = Path(tmp) / f"shader.{suffix}"
        dst = Path(tmp) / "shader.spv"
        src.write_text(source, encoding="utf-8")
        cmd = [glslang, "-V", "--target-env", target_env, "-S", stage, *extra, "-o", str(dst), str(src)]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if out.returncode != 0 or not dst.exists():
            # glslang prints the file name alone on the first line, then "ERROR: <file>:<line>: ..."
            lines = (out.stdout + out.stderr).replace(str(src), "<source>").splitlines()
            message = "\n".join(ln for ln in lines if ln.strip() and ln.strip() != "<source>")
            raise ShaderCompileError(f"glslang could not compile the {what} {stage} shader:\n{message}")
        return dst.read_bytes()


def compile_glsl(
    source: str, stage: str = "comp", defines: dict | None = None, *, target_env: str = DEFAULT_TARGET_ENV
) -> bytes:
    """Compile Vulkan GLSL (``#version 450``) to a SPIR-V binary: ``glslangValidator -V``.

    ``defines`` become ``-DNAME=VALUE`` (``None`` / ``True`` values: ``-DNAME``). Raises
    :class:`ShaderCompileError` with glslang's messages when the source does not compile.
    """
    return _compile(source, stage, stage, _define_flags(defines), target_env, "GLSL")


def compile_hlsl(
    source: str,
    entry: str,
    stage: str = "comp",
    defines: dict | None = None,
    *,
    target_env: str = DEFAULT_TARGET_ENV,
) -> bytes:
    """Compile HLSL to a SPIR-V binary with glslang's HLSL frontend: ``glslangValidator -D -e entry -V``.

    The SPIR-V entry point is named ``entry``. Raises :class:`ShaderCompileError` with glslang's
    messages when the source does not compile.
    """
    if not entry.isidentifier():
        raise ValueError(f"entry {entry!r} is not an identifier")
    return _compile(source, "hlsl", stage, ["-D", "-e", entry, *_define_flags(defines)], target_env, "HLSL")


def _words(spirv: bytes) -> tuple[int, ...]:
    if len(spirv) < 20 or len(spirv) % 4:
        raise ValueError(f"not a SPIR-V binary: {len(spirv)} bytes")
    for order in "<>":
        if struct.unpack_from(f"{order}I", spirv)[0] == SPIRV_MAGIC:
            return struct.unpack(f"{order}{len(spirv) // 4}I", spirv)
    raise ValueError("not a SPIR-V binary: bad magic number")


def optimize_spirv(spirv: bytes, unroll: bool = False) -> bytes:
    """``spirv-opt -O`` of a SPIR-V binary (wgpu accepts the result as well as glslang's own output).

    unroll : run ``--loop-unroll`` first, so loops with constant trip counts (the 4 influences) are
    counted as the GPU executes them.
    """
    spirv_opt = _tool("spirv-opt")
    with tempfile.TemporaryDirectory(prefix="bonevat-spirv-opt-") as tmp:
        src, dst = Path(tmp) / "in.spv", Path(tmp) / "out.spv"
        src.write_bytes(spirv)
        cmd = [spirv_opt, *(["--loop-unroll"] if unroll else []), "-O", str(src), "-o", str(dst)]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if out.returncode != 0 or not dst.exists():
            raise ShaderCompileError(f"spirv-opt -O failed:\n{(out.stdout + out.stderr).strip()}")
        return dst.read_bytes()


def spirv_instruction_count(spirv: bytes, optimize: bool = True, *, body_only: bool = False) -> int:
    """Number of instructions in a SPIR-V module, after ``spirv-opt -O`` when ``optimize``.

    Walks the binary (word count = high 16 bits of each instruction's first word) and counts every
    instruction after the 5-word header, debug names, decorations and types included; with
    ``body_only``, only those from ``OpFunction`` to ``OpFunctionEnd``. A size measure, not a cycle count.
    """
    words = _words(optimize_spirv(spirv) if optimize else bytes(spirv))
    count, i, in_function = 0, 5, False
    while i < len(words):
        length, opcode = words[i] >> 16, words[i] & 0xFFFF
        if length == 0 or i + length > len(words):
            raise ValueError(f"malformed SPIR-V: instruction at word {i} has word count {length}")
        in_function = in_function or opcode == _OP_FUNCTION
        count += in_function or not body_only
        in_function = in_function and opcode != _OP_FUNCTION_END
        i += length
    return count


def opcode_counts(spirv: bytes) -> dict[int, int]:
    """How many times each opcode occurs in the module's function bodies."""
    words = _words(spirv)
    counts: dict[int, int] = {}
    i, in_function = 5, False
    while i < len(words):
        length, opcode = words[i] >> 16, words[i] & 0xFFFF
        if length == 0 or i + length > len(words):
            raise ValueError(f"malformed SPIR-V: instruction at word {i} has word count {length}")
        in_function = in_function or opcode == _OP_FUNCTION
        if in_function:
            counts[opcode] = counts.get(opcode, 0) + 1
        in_function = in_function and opcode != _OP_FUNCTION_END
        i += length
    return counts
