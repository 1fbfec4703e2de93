"""Compile GLSL and HLSL to SPIR-V with glslang, and measure SPIR-V with SPIRV-Tools.

Needs ``glslangValidator`` (Debian: glslang-tools) and, for :func:`spirv_instruction_count` with
``optimize=True``, ``spirv-opt`` (spirv-tools). Both are looked up on PATH when called.

Target: SPIR-V 1.0 (``--target-env vulkan1.0``) by default, because the SPIR-V is executed through
wgpu, whose shader translator naga re-reads it (see :mod:`bonevat.gpu.compute`). What naga's SPIR-V
frontend (wgpu-native 27 / wgpu-py 0.32) does with glslang's output, found by running it on lavapipe:

* GLSL at ``vulkan1.1`` / ``vulkan1.2`` (SPIR-V 1.3 / 1.5) puts buffers in the ``StorageBuffer``
  storage class, and naga then ignores glslang's per-member ``NonWritable``: a ``readonly buffer`` is
  taken as read-write and the pipeline fails with "Storage class Storage { access: StorageAccess(LOAD) }
  doesn't match the shader Storage { access: StorageAccess(LOAD | STORE) }" (gfx-rs/wgpu#4916, open).
  At ``vulkan1.0`` glslang writes ``Uniform`` + ``BufferBlock`` and naga keeps them read-only.
  HLSL through glslang writes ``BufferBlock`` at every target and is unaffected.
* ``vulkan1.3`` (SPIR-V 1.6) is rejected for GLSL and HLSL alike: glslang declares the workgroup size
  with ``OpExecutionModeId`` and naga answers "unsupported instruction ExecutionModeId at EntryPoint".

Shader authors must also (each checked by the tests or found on lavapipe):

* GLSL: read the texture as ``uniform texture2D`` with ``texelFetch`` under
  ``#extension GL_EXT_samplerless_texture_functions : require`` (WebGPU has no combined
  image-samplers, so ``sampler2D`` cannot be bound); declare ``set = 0`` explicitly.
* HLSL: ``register(bN)`` / ``register(tN)`` / ``register(uN)`` map straight to binding N of set 0
  (space N = set N), so ``register(b0)`` (uniform), ``register(t1)`` (texture), ``register(t2)``...
  (inputs), ``register(uK)`` (outputs) match the harness; ``[[vk::binding(N, 0)]]`` works as well.
  glslang lays out cbuffers with HLSL packing (a float2 after a float sits at offset 4, where WGSL
  and std140 put it at 8): keep uniform members 16-byte aligned so every language agrees.

The GLSL/HLSL entry point keeps its name in the SPIR-V: ``main`` for GLSL, ``entry`` for HLSL.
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


def _optimize(spirv: bytes) -> bytes:
    spirv_opt = _tool("spirv-opt")
    with tempfile.TemporaryDirectory(prefix="bonevat-spirv-opt-") as tmp:
        src, dst = Path(tmp) / "in.spv", Path(tmp) / "out.spv"
        src.write_bytes(spirv)
        cmd = [spirv_opt, "-O", str(src), "-o", str(dst)]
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
    words = _words(_optimize(spirv) if optimize else bytes(spirv))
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
