"""Mutations of UsdSkel files (.usda, .usdc, .usdz), deterministic from a seed.

Bases are the seeds of :mod:`fuzz.seeds`: rigs written by Blender's USD exporter and rigs authored
with ``pxr``. Each format gets the damage suited to it:

* .usda, token and structure level: a number in an array poisoned (nan, inf, 1e39) or an index
  pushed out of range, an array element dropped (a count that no longer matches), a line removed,
  a prim duplicated or renamed to invalid bytes, prims nested thousands deep, the header changed,
  stage metadata (timeCodesPerSecond, metersPerUnit, upAxis) made absurd;
* .usdc, byte level: truncated, bytes flipped in the body, in the table of contents or in the
  bootstrap header (version, TOC offset);
* .usdz, zip level: an entry deflated (USD packages store), the archive truncated, a header byte
  flipped, an entry name that climbs out (``../``), an empty archive, a package whose root layer
  is not a layer;
* every format, hostile asset paths: a sublayer, reference, payload or value clip (``clips``
  assetPaths / manifestAssetPath / templateAssetPath) naming the canary outside the folder by an
  absolute path, ``../``, a bare name the search path resolves from the working directory, a
  package path with brackets, a symlink or FIFO inside the folder, a device.

Canaries in ``outside/``: ``canary.usda`` (a valid layer holding the marker), ``pkg.usdz`` (a
package around it) and, for the bracket route, ``outside.usdz``.
"""

from __future__ import annotations

import io
import random
import re
import struct
import warnings
import zipfile
from functools import cache

from fuzz.file_mutant import CANARY_ABS, OUTSIDE_ABS, SRC_ABS, FileMutant, fill
from fuzz.mutate import CANARY_MARKER
from fuzz.seeds import seeds

CANARY_USDA = "canary.usda"
CANARY_TEXT = (
    f'#usda 1.0\n(\n    doc = "{CANARY_MARKER.decode()}"\n)\n\n'
    f'def Xform "Canary" (\n    doc = "{CANARY_MARKER.decode()}"\n)\n{{\n}}\n'
).encode()


def _zip(members: dict[str, bytes], compress: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _outside() -> dict[str, bytes]:
    return {CANARY_USDA: CANARY_TEXT, "pkg.usdz": _zip({"canary.usda": CANARY_TEXT})}


def usd_bases() -> tuple[str, ...]:
    return tuple(seeds("usd"))


@cache
def _base(name: str) -> bytes:
    return seeds("usd")[name].read_bytes()


@cache
def _as_usda(name: str) -> bytes:
    """The text form of a binary or packaged base (what the text mutations edit)."""
    from pxr import Sdf

    path = seeds("usd")[name]
    if name.endswith(".usdz"):
        with zipfile.ZipFile(path) as z:
            first = z.namelist()[0]
        layer = Sdf.Layer.FindOrOpen(f"{path}[{first}]")
    else:
        layer = Sdf.Layer.FindOrOpen(str(path))
    return layer.ExportToString().encode()


# --- hostile asset paths ----------------------------------------------------------------------

HOSTILE = [
    CANARY_ABS,
    f"../outside/{CANARY_USDA}",
    f"{SRC_ABS}/../outside/{CANARY_USDA}",
    CANARY_USDA,  # no ./: USD's search path resolves it from the working directory (outside/)
    f"{OUTSIDE_ABS}/pkg.usdz[canary.usda]",
    "./pkg.usdz[canary.usda]",  # the decoy route: pkg.usdz a symlink to the package outside
    "link.usda",
    "a[b].usda",
    "fifo.usda",
    "/dev/zero",
    "/proc/self/environ",
    "file://" + CANARY_ABS,
    "folder.usda",
]


def _side_files(path: str) -> dict:
    if path == "link.usda":
        return {"link.usda": ("symlink", CANARY_ABS)}
    if path == "a[b].usda":
        return {"a[b].usda": ("symlink", CANARY_ABS)}
    if path == "./pkg.usdz[canary.usda]":
        return {"pkg.usdz": ("symlink", f"{OUTSIDE_ABS}/pkg.usdz"), "pkg.usdz[canary.usda]": CANARY_TEXT}
    if path == "fifo.usda":
        return {"fifo.usda": ("fifo",)}
    if path == "folder.usda":
        return {"folder.usda": None}
    return {}


def _animation_prim(text: str) -> str | None:
    m = re.search(r'def SkelAnimation "([^"]+)"', text)
    return m.group(1) if m else None


def hostile_asset(rng: random.Random, text: str) -> tuple[str, str, dict]:
    """``text`` (usda) with an asset path naming something outside, how, and the side files."""
    path = rng.choice(HOSTILE)
    route = rng.choice(["sublayer", "sublayer", "reference", "payload", "clips", "clips-template"])
    side = _side_files(path)
    if route == "sublayer":
        if re.search(r"^\(\n", text, re.M):
            text = re.sub(r"^\(\n", f"(\n    subLayers = [@{path}@]\n", text, count=1, flags=re.M)
        else:
            text = text.replace("\n", f"\n(\n    subLayers = [@{path}@]\n)\n", 1)
    elif route in ("reference", "payload"):
        key = "references" if route == "reference" else "payload"
        text, n = re.subn(
            r'def SkelRoot "([^"]+)"', rf'def SkelRoot "\1" (\n    prepend {key} = @{path}@\n)', text, count=1
        )
        if not n:
            text += f'\ndef Xform "Extra" (\n    prepend {key} = @{path}@\n)\n{{\n}}\n'
    else:
        anim = _animation_prim(text) or "Anim"
        if route == "clips":
            clip = (
                f"            asset[] assetPaths = [@{path}@]\n"
                f"            asset manifestAssetPath = @{path}@\n"
                f"            double2[] active = [(0, 0)]\n            double2[] times = [(0, 0)]\n"
            )
        else:
            clip = f'            string templateAssetPath = "{path.replace("canary", "canary#")}"\n'
            clip += "            double templateStartTime = 0\n            double templateEndTime = 1\n"
            clip += "            double templateStride = 1\n"
        block = "    clips = {\n        dictionary default = {\n"
        block += f'{clip}            string primPath = "/{anim}"\n'
        block += "        }\n    }\n"
        m = re.search(rf'def SkelAnimation "{re.escape(anim)}"( \(\n)?', text)
        if m is None:
            text += f'\ndef SkelAnimation "ClipAnim" (\n{block})\n{{\n}}\n'
        elif m.group(1):
            text = text[: m.end()] + block + text[m.end() :]
        else:
            text = text[: m.end()] + f" (\n{block})" + text[m.end() :]
    return text, f"{route} → @{path}@", side


# --- .usda text mutations --------------------------------------------------------------------

NUMBER = re.compile(rb"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")


def _usda_op(rng: random.Random, text: bytes) -> tuple[bytes, str]:
    kind = rng.choice(
        [
            "number",
            "number",
            "index",
            "drop-element",
            "drop-line",
            "duplicate-prim",
            "bad-name",
            "deep",
            "header",
            "metadata",
            "truncate",
            "zero-matrix",
        ]
    )
    if kind in ("number", "index"):
        hits = list(NUMBER.finditer(text))
        if not hits:
            return text, "no number"
        h = rng.choice(hits)
        new = rng.choice(
            [b"nan", b"inf", b"-inf", b"1e39", b"-1e39", b"1e309"]
            if kind == "number"
            else [b"2147483647", b"-2147483648", b"99999", b"-1"]
        )
        return text[: h.start()] + new + text[h.end() :], f"number {h.group().decode()} → {new.decode()}"
    if kind == "drop-element":
        arrays = [m for m in re.finditer(rb"\[([^\[\]\n]{3,})\]", text)]
        if not arrays:
            return text, "no array"
        m = rng.choice(arrays)
        items = m.group(1).split(b",")
        if len(items) < 2:
            return text, "array of one"
        del items[rng.randrange(len(items))]
        return text[: m.start(1)] + b",".join(items) + text[m.end(1) :], "an array element dropped"
    if kind == "drop-line":
        lines = text.split(b"\n")
        k = rng.randrange(len(lines))
        return b"\n".join(lines[:k] + lines[k + 1 :]), f"line {k} removed ({lines[k].strip()[:60]!r})"
    if kind == "duplicate-prim":
        return text.replace(b'def Skeleton "', b'def Skeleton "Dup" {\n}\ndef Skeleton "', 1) + text[
            text.find(b"def ") :
        ], "prims duplicated"
    if kind == "bad-name":
        bad = rng.choice([b"\xff\xfe", b"a\x1bb", b"x" * 10000, b"", b"1abc", b"a b"])
        m = re.search(rb'def (Skeleton|Mesh|SkelAnimation|SkelRoot) "([^"]+)"', text)
        if not m:
            return text, "no prim"
        return text[: m.start(2)] + bad + text[m.end(2) :], f"{m.group(1).decode()} renamed {bad[:20]!r}"
    if kind == "deep":
        depth = rng.choice([100, 3000, 20000])
        nest = b"".join(b'def Xform "n%d" {\n' % i for i in range(depth)) + b"}\n" * depth
        return text + b"\n" + nest, f"prims nested {depth} deep"
    if kind == "header":
        new = rng.choice([b"#usda 9.0", b"", b"#sdf 1.4.32", b"#usda 1.0 \xff"])
        return new + text[text.find(b"\n") :], f"header → {new!r}"
    if kind == "metadata":
        key = rng.choice([b"timeCodesPerSecond", b"metersPerUnit", b"startTimeCode", b"endTimeCode"])
        val = rng.choice([b"0", b"-1", b"nan", b"inf", b"1e308", b'"x"'])
        if key in text:
            text = re.sub(key + rb" = [^\n]*", key + b" = " + val, text, count=1)
        else:
            text = re.sub(rb"^\(\n", b"(\n    " + key + b" = " + val + b"\n", text, count=1, flags=re.M)
        return text, f"{key.decode()} = {val.decode()}"
    if kind == "zero-matrix":
        m = re.search(rb"(restTransforms|bindTransforms) = \[\( \(", text)
        if not m:
            return text, "no transforms"
        end = text.find(b") )", m.end())
        zero = b"(0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0"
        return text[: m.end() - 1] + zero + text[end:], f"the first of {m.group(1).decode()} is a zero matrix"
    f = rng.random()
    return text[: int(len(text) * f)], f"truncated to {f:.3f}"


# --- .usdc bytes --------------------------------------------------------------------------------


def _usdc_op(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    kind = rng.choice(["truncate", "flip", "flips", "toc", "toc-offset", "version", "tail-flips"])
    d = bytearray(data)
    if kind == "truncate":
        f = rng.choice([rng.random(), 0.999, 0.01])
        return data[: int(len(data) * f)], f"truncated to {f:.4f}"
    if kind in ("flip", "flips"):
        n = 1 if kind == "flip" else rng.randrange(2, 50)
        for _ in range(n):
            d[rng.randrange(88, len(d))] ^= rng.randrange(1, 256)
        return bytes(d), f"{n} bytes flipped in the body"
    if kind == "toc-offset":
        v = rng.choice([0, 8, len(data) + 1000, 2**63 - 1, len(data) - 4])
        d[16:24] = struct.pack("<Q", v)
        return bytes(d), f"TOC offset → {v}"
    if kind == "version":
        d[8:11] = bytes(rng.choice([(0, 0, 0), (9, 9, 9), (0, 12, 0)]))
        return bytes(d), "crate version changed"
    (toc,) = struct.unpack_from("<Q", data, 16)
    toc = toc if 0 < toc < len(data) else len(data) - 200
    n = rng.randrange(1, 12)
    for _ in range(n):
        d[rng.randrange(max(88, toc - 2000 if kind == "tail-flips" else toc), len(d))] ^= rng.randrange(
            1, 256
        )
    return bytes(d), f"{n} bytes flipped {'near' if kind == 'tail-flips' else 'in'} the table of contents"


# --- .usdz zip level ----------------------------------------------------------------------------


def _members(name: str) -> dict[str, bytes]:
    with zipfile.ZipFile(seeds("usd")[name]) as z:
        return {n: z.read(n) for n in z.namelist()}


def _usdz_op(rng: random.Random, name: str, members: dict[str, bytes]) -> tuple[bytes, str, dict]:
    kind = rng.choice(
        ["deflate", "truncate", "flip-header", "climb", "empty", "not-layer", "inner-hostile", "duplicate"]
    )
    side: dict = {}
    if kind == "deflate":
        return _zip(members, compress=True), "entries deflated", side
    if kind == "truncate":
        data = _zip(members)
        f = rng.random()
        return data[: int(len(data) * f)], f"archive truncated to {f:.3f}", side
    if kind == "flip-header":
        data = bytearray(_zip(members))
        heads = [m.start() for m in re.finditer(rb"PK\x03\x04|PK\x01\x02|PK\x05\x06", data)]
        at = rng.choice(heads) + rng.randrange(4, 30)
        data[at % len(data)] ^= rng.randrange(1, 256)
        return bytes(data), f"zip header byte at {at} flipped", side
    if kind == "climb":
        first = next(iter(members))
        return _zip({"../" + first: members[first], **members}), "an entry named ../…", side
    if kind == "empty":
        return _zip({}), "an empty archive", side
    if kind == "not-layer":
        return _zip({"readme.txt": b"hello", **members}), "the first entry is not a layer", side
    if kind == "duplicate":
        first = next(iter(members))
        buf = io.BytesIO()
        with warnings.catch_warnings(), zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
            warnings.simplefilter("ignore")
            for n, data in [*members.items(), (first, b"#usda 1.0\n")]:
                z.writestr(n, data)
        return buf.getvalue(), f"{first} twice, the second an empty layer", side
    # a layer inside the package that names something outside (package-internal layers)
    inner = _as_usda(name).decode()
    text, how, side = hostile_asset(rng, inner)
    inner_name = next(iter(members))
    rest = {k: v for k, v in members.items() if k != inner_name}
    return (
        _zip({"root.usda": text.encode(), **rest}),
        f"the package's root layer: {how}",
        side,
    )


# --- drawing a mutant ---------------------------------------------------------------------------


def make_usd_mutant(seed: int, bases: tuple[str, ...] | None = None) -> FileMutant:
    """The USD mutant of ``seed``: the same seed gives the same mutant, in any process."""
    rng = random.Random(seed)
    base = rng.choice(sorted(bases or usd_bases()))
    ext = base[base.rindex(".") :]
    m = FileMutant(seed, base, f"mutant{ext}", {}, _outside(), "usd")
    hostile = rng.random() < 0.3
    if ext == ".usdz":
        members = _members(base)
        data, what, side = _usdz_op(rng, base, members)
        if hostile and "root layer" not in what:
            text, how, side = hostile_asset(rng, _as_usda(base).decode())
            data = _zip(
                {"root.usda": text.encode(), **{k: v for k, v in members.items() if k != next(iter(members))}}
            )
            what = f"the package's root layer: {how}"
        m.mutations.append(f"zip: {what}")
        m.files.update(side)
        m.files[m.entry] = _filled_zip(data)  # placeholders inside the archive filled when written
        return m
    if hostile:
        text, how, side = hostile_asset(rng, _as_usda(base).decode())
        m.mutations.append(f"asset path: {how}")
        m.files.update(side)
        if ext == ".usdc":
            m.files[m.entry] = _usdc_from_text(text.encode())
        else:
            m.files[m.entry] = text.encode()
        if rng.random() < 0.5:
            return m
    if ext == ".usda":
        text = m.files.get(m.entry, _base(base))
        for _ in range(rng.choices([1, 2], weights=[0.7, 0.3])[0]):
            text, what = _usda_op(rng, text)
            m.mutations.append(f"text: {what}")
        m.files[m.entry] = text
    else:
        data = m.files.get(m.entry, _base(base))
        if callable(data):
            m.files[m.entry] = _then_bytes(data, rng.getrandbits(32))
            m.mutations.append("bytes: damaged after the asset path was written")
        else:
            data, what = _usdc_op(rng, data)
            m.mutations.append(f"bytes: {what}")
            m.files[m.entry] = data
    return m


def _usdc_from_text(text: bytes):
    """A .usdc written by pxr from ``text`` once the placeholders are filled."""

    def render(subs: dict[str, str]) -> bytes:
        import tempfile
        from pathlib import Path

        from pxr import Sdf

        layer = Sdf.Layer.CreateAnonymous(".usda")
        layer.ImportFromString(fill(text, subs).decode())
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "m.usdc"
            layer.Export(str(out))
            return out.read_bytes()

    return render


def _then_bytes(render, op_seed: int):
    def again(subs: dict[str, str]) -> bytes:
        data, _ = _usdc_op(random.Random(op_seed), render(subs))
        return data

    return again


def _filled_zip(data: bytes):
    """The archive with placeholders in its members filled (each member rewritten, stored)."""

    def render(subs: dict[str, str]) -> bytes:
        if (
            CANARY_ABS.encode() not in data
            and SRC_ABS.encode() not in data
            and OUTSIDE_ABS.encode() not in data
        ):
            return data
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                members = {n: fill(z.read(n), subs) for n in z.namelist()}
        except zipfile.BadZipFile:
            return fill(data, subs)
        return _zip(members)

    return render
