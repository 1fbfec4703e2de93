"""Bone textures as OpenEXR, through OpenEXR's own Python bindings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bonevat.errors import InputError


def write_exr(path: str | Path, image: np.ndarray) -> None:
    """Write an (H, W, 4) float16 or float32 image as one RGBA part, ZIP-compressed (lossless)."""
    import OpenEXR

    if image.dtype not in (np.float16, np.float32) or image.ndim != 3 or image.shape[2] != 4:
        raise ValueError(f"expected (H, W, 4) float16/float32, got {image.shape} {image.dtype}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGBA": np.ascontiguousarray(image)}) as f:
        f.write(str(path))


def read_exr(path: str | Path) -> np.ndarray:
    """Read an RGBA EXR written by :func:`write_exr` → (H, W, 4) in its stored dtype."""
    import OpenEXR

    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            if "RGBA" not in channels:
                raise InputError(path, f"EXR has channels {sorted(channels)}, not RGBA")
            return np.array(channels["RGBA"].pixels)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(path, f"cannot read EXR: {exc}") from None
