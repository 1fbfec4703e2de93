"""Copy fflate's browser build into bonevat-babylon, with its MIT licence as a header.

Babylon.js's EXR loader decompresses ZIP-compressed EXRs (what ``bonevat bake`` writes) with
fflate, which it loads with a script tag from ``ExrLoaderGlobalConfiguration.FFLATEUrl`` (a CDN by
default). Every bake ships this copy beside ``bonevat_babylon.js`` so that it loads with no network.

    python tools/vendor_fflate.py            # from node_modules/fflate (the version package-lock.json pins)
    python tools/vendor_fflate.py --check    # exit 1 when the packaged copy differs from that
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "node_modules" / "fflate"
TARGET = ROOT / "src" / "bonevat" / "web" / "bonevat-babylon" / "fflate.js"


def vendored_text(source: Path = SOURCE) -> str:
    version = json.loads((source / "package.json").read_text())["version"]
    licence = (source / "LICENSE").read_text().strip()
    header = "\n".join(
        ["/*", f" * fflate {version} (npm fflate, umd/index.js), shipped with bonevat-babylon.", " *"]
    )
    header += "\n" + "\n".join(f" * {line}".rstrip() for line in licence.splitlines()) + "\n */\n"
    return header + (source / "umd" / "index.js").read_text()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the packaged copy is stale")
    args = parser.parse_args(argv)
    if not (SOURCE / "package.json").exists():
        print(f"{SOURCE}: not installed (npm ci)", file=sys.stderr)
        return 2
    text = vendored_text()
    if args.check:
        if not TARGET.exists() or TARGET.read_text() != text:
            print(
                f"{TARGET}: differs from node_modules/fflate; run python tools/vendor_fflate.py",
                file=sys.stderr,
            )
            return 1
        return 0
    TARGET.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
