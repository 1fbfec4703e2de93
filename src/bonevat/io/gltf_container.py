"""The glTF container: GLB chunks or JSON, the schema check, and the bytes of buffers and images.

Everything a source file names is read through :class:`Resources`, which never leaves the source's
own folder: a URI is either a ``data:`` URI or a relative path to a regular file inside the folder
that holds the source (no ``..``, no absolute path, no percent-encoded escape, no symbolic link out
of the folder, no device, FIFO or directory). Sizes are checked against the bytes that exist before
anything is allocated.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import stat
import struct
import warnings
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlsplit

from bonevat.errors import InputError
from bonevat.io.gltf_schema import SCHEMA, Arr, Obj, SchemaError, check_document, undeclared

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
#: An accessor without a buffer view (zeros, or sparse) may describe at most this many times the
#: bytes of the source and its buffers, plus ``VIRTUAL_ACCESSOR_FLOOR``: sparse accessors replace a
#: few elements of a range the file's own geometry already spans, so a real one is far below it.
VIRTUAL_ACCESSOR_FACTOR = 16
VIRTUAL_ACCESSOR_FLOOR = 1 << 20
#: Largest external image carried into the output, in bytes.
MAX_IMAGE_BYTES = 1 << 30


def load_document(path: Path) -> tuple[dict, bytes | None, bytes]:
    """Read ``path`` (.glb or .gltf) → (JSON document checked against the schema, GLB BIN chunk or
    None, the file's raw bytes). Raises InputError naming the file and the problem."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        raise InputError(path, "is not a regular file")
    if path.suffix.lower() not in (".glb", ".gltf"):
        raise InputError(path, f"unsupported file type '{path.suffix}'", "bonevat reads .glb and .gltf")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.strerror or exc})") from None
    if raw[:4] == GLB_MAGIC:
        text, blob = _glb_chunks(path, raw)
    elif path.suffix.lower() == ".glb":
        raise InputError(path, "not a GLB file (missing 'glTF' magic)")
    else:
        text, blob = raw, None
    doc = _parse_json(path, text)
    try:
        check_document(doc)
    except SchemaError as exc:
        raise InputError(path, f"is not valid glTF: {exc}") from None
    version = str(doc["asset"]["version"])
    if not version.startswith("2."):
        raise InputError(path, f"glTF version {version!r} is not 2.x")
    return doc, blob, raw


def _glb_chunks(path: Path, raw: bytes) -> tuple[bytes, bytes | None]:
    """The JSON and BIN chunks of a GLB, every length checked against the file."""
    if len(raw) < 20:
        raise InputError(path, f"GLB is truncated ({len(raw)} bytes, its header alone is 20)")
    _, version, length = struct.unpack_from("<4sII", raw, 0)
    if version != 2:
        raise InputError(path, f"GLB container version {version} is not 2")
    if length > len(raw):
        raise InputError(path, f"GLB is truncated: its header says {length} bytes, the file has {len(raw)}")
    chunks, at = [], 12
    while at + 8 <= length:
        size, kind = struct.unpack_from("<II", raw, at)
        if at + 8 + size > length:
            raise InputError(path, f"GLB chunk at byte {at} runs {size} bytes past the end of the file")
        chunks.append((kind, raw[at + 8 : at + 8 + size]))
        at += 8 + size
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise InputError(path, "GLB does not start with a JSON chunk")
    blob = next((data for kind, data in chunks[1:] if kind == CHUNK_BIN), None)
    return chunks[0][1], blob


def _parse_json(path: Path, text: bytes) -> dict:
    def no_constants(name):
        raise ValueError(f"{name} is not JSON")

    try:
        doc = json.loads(text.decode("utf-8-sig"), parse_constant=no_constants)
    except UnicodeDecodeError:
        raise InputError(path, "glTF JSON is not UTF-8 text") from None
    except (ValueError, RecursionError) as exc:
        raise InputError(path, f"glTF JSON does not parse ({str(exc)[:80]})") from None
    if not isinstance(doc, dict):
        raise InputError(path, "glTF JSON is not an object")
    return doc


#: Top-level arrays whose objects bonevat carries into its output as pygltflib objects, whole.
CARRIED = ("materials", "textures", "samplers", "images")


def to_pygltflib(doc: dict, path: Path):
    """The materials, textures, samplers and images of the checked document as a
    ``pygltflib.GLTF2`` (what the material carry-over and the GLB writer use).

    Every other object goes through pygltflib only if it holds a property the schema does not
    declare (``extras``, ``extensions``, ...): those are what pygltflib types but the schema check
    did not see, and a wrong type there is refused here as before. The objects that hold only
    declared properties passed the schema check already and are not parsed twice; they are also
    most of a large file (an animation library's thousands of accessors and channels), which
    bonevat reads straight from the JSON.
    """
    import pygltflib

    probe = {}
    for key, value in doc.items():
        check = SCHEMA.fields.get(key)
        if key in CARRIED or not isinstance(check, Arr) or not isinstance(check.item, Obj):
            probe[key] = value
        else:
            probe[key] = [x for x in value if undeclared(x, check.item)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pygltflib warns about optional fields it calls required
        try:
            return pygltflib.GLTF2.gltf_from_json(json.dumps(probe))
        except (TypeError, ValueError, AttributeError, KeyError) as exc:
            # a property bonevat does not read but pygltflib types (a camera's, an extension's)
            raise InputError(
                path, f"is not valid glTF: a property has the wrong type ({str(exc)[:80]})"
            ) from None


class Resources:
    """Bytes of the document's buffers, buffer views and images, read only from inside the
    source's folder (see the module docstring)."""

    def __init__(self, doc: dict, blob: bytes | None, path: Path, raw_size: int):
        self.doc = doc
        self.blob = blob
        self.path = path
        self.folder = path.resolve().parent
        self._buffers: dict[int, bytes] = {}
        external = 0
        for i, buf in enumerate(doc.get("buffers") or []):
            uri = buf.get("uri")
            if uri and not uri.startswith("data:"):
                external += min(buf["byteLength"], self.local_file(uri, f"buffer {i}").stat().st_size)
        #: bytes an accessor with no buffer view may describe (see VIRTUAL_ACCESSOR_FACTOR)
        self.virtual_budget = VIRTUAL_ACCESSOR_FACTOR * (raw_size + external) + VIRTUAL_ACCESSOR_FLOOR

    def local_file(self, uri: str, what: str) -> Path:
        """The file inside the source's folder that a relative ``uri`` names."""
        parts = urlsplit(uri)
        if parts.scheme or parts.netloc:
            raise InputError(
                self.path, f"{what} has URI '{_clip(uri)}'; only data: and relative paths are read"
            )
        rel = unquote(parts.path)
        pure = PurePosixPath(rel.replace("\\", "/"))
        escapes = pure.is_absolute() or ".." in pure.parts or ":" in "".join(pure.parts[:1])
        if not pure.parts or "\x00" in rel or escapes:
            raise InputError(
                self.path, f"{what} has URI '{_clip(uri)}', which names a file outside the source's folder"
            )
        target = self.folder / Path(*pure.parts)
        try:
            real = target.resolve(strict=True)
            mode = os.stat(real).st_mode
        except (OSError, RuntimeError):
            raise InputError(self.path, f"{what} refers to '{_clip(uri)}', which does not exist") from None
        if not real.is_relative_to(self.folder):
            raise InputError(
                self.path, f"{what} has URI '{_clip(uri)}', which links to a file outside the source's folder"
            )
        if not stat.S_ISREG(mode):
            raise InputError(self.path, f"{what} refers to '{_clip(uri)}', which is not a regular file")
        return real

    def _data_uri(self, uri: str, what: str) -> tuple[bytes, str | None]:
        head, comma, body = uri.partition(",")
        if not comma or not head.endswith(";base64"):
            raise InputError(self.path, f"{what} has a data URI that is not base64")
        try:
            data = base64.b64decode(body, validate=True)
        except (binascii.Error, ValueError):
            raise InputError(self.path, f"{what} has a data URI that does not decode as base64") from None
        return data, head[5:].split(";")[0] or None

    def buffer(self, i: int) -> bytes:
        if i in self._buffers:
            return self._buffers[i]
        buf = self.doc["buffers"][i]
        uri, length = buf.get("uri"), buf["byteLength"]
        what = f"buffer {i}"
        if uri is None:
            if i != 0 or self.blob is None:
                raise InputError(self.path, f"{what} has no URI and the file has no GLB binary chunk")
            data = self.blob
        elif uri.startswith("data:"):
            data = self._data_uri(uri, what)[0]
        else:
            f = self.local_file(uri, what)
            size = f.stat().st_size
            if size < length:  # checked before reading: byteLength may claim a terabyte
                raise InputError(self.path, f"{what} '{_clip(uri)}' holds {size} bytes, declares {length}")
            with open(f, "rb") as fh:
                data = fh.read(length)
        if len(data) < length:
            raise InputError(self.path, f"{what} holds {len(data)} bytes, declares {length}")
        self._buffers[i] = data
        return data

    def view(self, i: int) -> tuple[memoryview, int | None]:
        """The bytes of buffer view ``i`` (a view into its buffer, not a copy) and its byteStride."""
        bv = self.doc["bufferViews"][i]
        data = self.buffer(bv["buffer"])
        start, length = bv.get("byteOffset", 0), bv["byteLength"]
        if start + length > len(data):
            raise InputError(
                self.path,
                f"buffer view {i} spans bytes {start}..{start + length} of buffer {bv['buffer']}, "
                f"which holds {len(data)}",
            )
        return memoryview(data)[start : start + length], bv.get("byteStride")

    def image(self, i: int) -> tuple[bytes, str | None]:
        img = self.doc["images"][i]
        what = f"image {i}"
        if img.get("bufferView") is not None:
            return bytes(self.view(img["bufferView"])[0]), img.get("mimeType")
        uri = img.get("uri")
        if not uri:
            return b"", img.get("mimeType")
        if uri.startswith("data:"):
            data, mime = self._data_uri(uri, what)
            return data, img.get("mimeType") or mime
        f = self.local_file(uri, what)
        if f.stat().st_size > MAX_IMAGE_BYTES:
            raise InputError(self.path, f"{what} '{_clip(uri)}' is over {MAX_IMAGE_BYTES >> 20} MiB")
        return f.read_bytes(), img.get("mimeType")


def _clip(text: str, n: int = 60) -> str:
    text = text.encode("unicode_escape").decode("ascii")
    return text if len(text) <= n else text[: n - 3] + "..."
