"""GPU test harness: run one compute dispatch on a WebGPU adapter and compile GLSL/HLSL to SPIR-V.

:mod:`bonevat.gpu.compute` runs WGSL or SPIR-V compute shaders through wgpu-py (on a machine without a
GPU, Mesa's lavapipe Vulkan driver); :mod:`bonevat.gpu.spirv` wraps glslang and SPIRV-Tools. Neither
wgpu nor the command-line tools are needed to import bonevat: they are loaded on first use.
"""
