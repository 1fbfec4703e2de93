#!/usr/bin/env bash
# Install what the browser tests need (tests/test_browser.py, tests/test_view.py): Debian's chromium
# (headless, WebGL2 and WebGPU through SwiftShader on the CPU). playwright-core and three come from
# npm (package.json, `npm ci`); playwright never downloads a browser here, it drives this one.
# Idempotent: installs nothing when chromium is already on PATH. Debian/Ubuntu only; root or sudo.
set -euo pipefail

if command -v chromium >/dev/null 2>&1; then
  echo "install_browser: chromium already present ($(command -v chromium))"
  exit 0
fi

sudo=()
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null 2>&1 || { echo "install_browser: need root to install chromium" >&2; exit 1; }
  sudo=(sudo)
fi

echo "install_browser: installing chromium"
export DEBIAN_FRONTEND=noninteractive
"${sudo[@]}" apt-get update -qq
"${sudo[@]}" apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >/dev/null

command -v chromium >/dev/null 2>&1 || { echo "install_browser: chromium still missing after apt-get install" >&2; exit 1; }
