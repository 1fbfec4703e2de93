#!/usr/bin/env bash
# Install what the GPU shader tests need (tests/test_gpu_compute.py): Mesa's lavapipe Vulkan driver
# (a CPU Vulkan device for wgpu), glslang (GLSL/HLSL -> SPIR-V) and SPIRV-Tools (spirv-opt, spirv-dis).
# Idempotent: installs nothing when glslangValidator, spirv-opt and the lavapipe ICD are all present.
# Debian/Ubuntu only; run as root (or with sudo available). wgpu-py itself comes from pip (wgpu).
set -euo pipefail

lavapipe_icd() { compgen -G "/usr/share/vulkan/icd.d/lvp_icd*.json" >/dev/null; }

need=()
command -v glslangValidator >/dev/null 2>&1 || need+=(glslang-tools)
command -v spirv-opt >/dev/null 2>&1 || need+=(spirv-tools)
lavapipe_icd || need+=(mesa-vulkan-drivers)

if [ ${#need[@]} -eq 0 ]; then
  echo "install_gpu_tools: glslangValidator, spirv-opt and lavapipe already present"
  exit 0
fi

sudo=()
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null 2>&1 || { echo "install_gpu_tools: need root to install ${need[*]}" >&2; exit 1; }
  sudo=(sudo)
fi

echo "install_gpu_tools: installing ${need[*]}"
export DEBIAN_FRONTEND=noninteractive
"${sudo[@]}" apt-get update -qq
"${sudo[@]}" apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null

missing=()
command -v glslangValidator >/dev/null 2>&1 || missing+=(glslangValidator)
command -v spirv-opt >/dev/null 2>&1 || missing+=(spirv-opt)
lavapipe_icd || missing+=("/usr/share/vulkan/icd.d/lvp_icd*.json")
if [ ${#missing[@]} -gt 0 ]; then
  echo "install_gpu_tools: still missing after apt-get install: ${missing[*]}" >&2
  exit 1
fi
