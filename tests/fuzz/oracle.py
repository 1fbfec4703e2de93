"""The oracle: run one mutant through bonevat and list every way it broke the bad-input contract.

The contract: an input either bakes, with outputs that hold only finite numbers, or fails with
bonevat's own error type, one line naming the file, exit status 2 from the CLI, no traceback, no
warning printed by numpy, and nothing left behind. No file outside the source's folder is read.

:func:`run_api` calls ``bake`` (then ``write_bake``, ``inspect_file`` and, for some, ``verify``) in
this process under an audit hook, a warnings recorder and an alarm; :func:`run_cli` runs the
``bonevat bake`` command in a subprocess with an address-space limit. Both return an
:class:`Outcome`; an empty ``failures`` list means the contract held.
"""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import bonevat
from fuzz import os_watch
from fuzz.file_mutant import FileMutant
from fuzz.mutate import CANARY_MARKER, CANARY_NAME, ENTRY_STEM, Mutant, materialize, parse_glb

BONEVAT_DIR = Path(bonevat.__file__).resolve().parent
AUDITED_CLI = Path(__file__).with_name("audited_cli.py")
DEFAULT_TIMEOUT = 20.0
DEFAULT_MEMORY = 4 << 30
#: Warning categories Python does not show by default: they never reach a user's terminal.
SILENT_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)
#: Phrases of Python's own exception messages: an error line holding one leaks internals.
INTERNAL_PHRASES = re.compile(
    r"Traceback|NoneType|object has no attribute|not subscriptable|unsupported operand|"
    r"object is not|invalid literal for|takes \d+ positional|unhashable type|"
    r"\b(?:Key|Attribute|Type|Index|Value|Zero[A-Za-z]*|Recursion|Memory|Overflow|LinAlg|OS|"
    r"IsADirectory|FileNotFound|Permission|UnicodeDecode|JSONDecode)Error\b"
)
#: Characters that break "one line" (str.splitlines splits on these) or drive a terminal.
CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
MAX_MESSAGE = 2000


class FuzzTimeout(BaseException):
    """Raised by the alarm in the middle of a run that took too long (a BaseException, so that
    ``except Exception`` in the code under test cannot swallow it)."""


class OutsideRead(BaseException):
    """Raised by the audit hook when the code under test opens a file it must not read."""


@dataclass
class Failure:
    """One broken promise. kind: exception, timeout, memory, warning, nonfinite, outside-read,
    canary, message, partial-output, exit-status, stderr, crash. site: innermost bonevat frame
    ("bonevat/io/gltf_reader.py:123"), or the output file for nonfinite/canary."""

    kind: str
    detail: str
    site: str = ""
    exc_type: str = ""

    @property
    def key(self) -> str:
        """What groups failures of one cause: kind, exception type and site."""
        return " ".join(x for x in (self.kind, self.exc_type, self.site) if x)


@dataclass
class Outcome:
    """A mutant's run. status: "baked", "clean" (a BonevatError), or "failed" (see failures)."""

    seed: int
    base: str
    mode: str
    mutations: list[str]
    status: str = "baked"
    message: str = ""
    seconds: float = 0.0
    failures: list[Failure] = field(default_factory=list)

    def fail(self, kind: str, detail: str, site: str = "", exc_type: str = "") -> None:
        self.failures.append(Failure(kind, detail[:2000], site, exc_type))
        self.status = "failed"

    def describe(self) -> str:
        lines = [f"seed {self.seed} ({self.mode}), base {self.base}: " + "; ".join(self.mutations)]
        lines += [f"  {f.key}: {f.detail}" for f in self.failures]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return asdict(self)


# --- where things happened -----------------------------------------------------------------------


def _rel(filename: str) -> str | None:
    try:
        return "bonevat/" + Path(filename).resolve().relative_to(BONEVAT_DIR).as_posix()
    except ValueError:
        return None


def bonevat_site(tb) -> str:
    """The innermost bonevat frame of a traceback as "bonevat/file.py:line", else the innermost
    frame's file:line."""
    frames = traceback.extract_tb(tb)
    for fr in reversed(frames):
        rel = _rel(fr.filename)
        if rel:
            return f"{rel}:{fr.lineno}"
    here = Path(__file__).parent
    frames = [fr for fr in frames if Path(fr.filename).parent != here] or frames
    return f"{Path(frames[-1].filename).name}:{frames[-1].lineno}" if frames else "?"


def _stack_site() -> str:
    for fr in reversed(traceback.extract_stack()):
        rel = _rel(fr.filename)
        if rel:
            return f"{rel}:{fr.lineno}"
    return "?"


# --- reads outside the source folder -------------------------------------------------------------


class Watch:
    """While active, every ``open`` outside the allowed folders is recorded and refused."""

    active: Watch | None = None
    installed = False

    def __init__(self, allowed: list[Path], raise_on_read: bool = True):
        self.allowed = [os.path.realpath(p) for p in allowed]
        self.allowed += [os.path.realpath(p) for p in sys.path if p and os.path.isdir(p)]
        self.allowed += [os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, BONEVAT_DIR)]
        self.allowed += ["/dev/null"]
        # numba, imported with bonevat's compiled kernels, reads the CPU's features and its own cache
        self.allowed += ["/proc/cpuinfo", "/sys/devices/system/cpu", os.path.expanduser("~/.cache/numba")]
        self.raise_on_read = raise_on_read
        self.reads: list[tuple[str, str]] = []

    @classmethod
    def install(cls) -> None:
        if not cls.installed:
            sys.addaudithook(_audit)
            cls.installed = True

    def __enter__(self) -> Watch:
        Watch.install()
        Watch.active = self
        return self

    def __exit__(self, *exc) -> None:
        Watch.active = None

    def check(self, path: str, mode: str) -> None:
        real = os.path.realpath(os.path.abspath(path))
        if any(real == a or real.startswith(a.rstrip("/") + "/") for a in self.allowed):
            return
        self.reads.append((real, _stack_site()))
        if self.raise_on_read:
            Watch.active = None  # the traceback machinery may open files too
            raise OutsideRead(f"opened {real!r} ({mode})")


def _audit(event: str, args) -> None:
    watch = Watch.active
    if watch is None or event != "open":
        return
    path, mode = args[0], args[1]
    if isinstance(path, int) or path is None:
        return
    if isinstance(mode, str) and not any(c in mode for c in "r+") and mode:
        return  # writing the output is not reading
    watch.check(os.fsdecode(path), str(mode))


# --- alarms --------------------------------------------------------------------------------------


def _on_alarm(signum, frame):
    raise FuzzTimeout("time limit reached")


class Alarm:
    def __init__(self, seconds: float):
        self.seconds = seconds

    def __enter__(self):
        self.old = signal.signal(signal.SIGALRM, _on_alarm)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self.old)


# --- checks --------------------------------------------------------------------------------------


def message_problems(text: str, entry: str) -> list[str]:
    """Why an error line is not one clear line naming the file (empty when it is)."""
    out = []
    if CONTROL.search(text):
        out.append(f"control character {CONTROL.search(text).group()!r} in the message")
    if entry not in text and ENTRY_STEM not in text:
        out.append("does not name the file")
    if INTERNAL_PHRASES.search(text):
        out.append(f"leaks internals ({INTERNAL_PHRASES.search(text).group()!r})")
    if len(text) > MAX_MESSAGE:
        out.append(f"{len(text)} characters long")
    return out


def _finite_json(value, where: str, out: list[str]) -> None:
    if isinstance(value, float) and not np.isfinite(value):
        out.append(f"{where} = {value}")
    elif isinstance(value, dict):
        for k, v in value.items():
            _finite_json(v, f"{where}.{k}", out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _finite_json(v, f"{where}[{i}]", out)


def _strict_json(data: bytes | str):
    def refuse(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(data, parse_constant=refuse)


GLB_FLOAT_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def glb_nonfinite(data: bytes) -> list[str]:
    """Non-finite numbers in a GLB: in its JSON and in every float32 accessor."""
    try:
        doc, blob = parse_glb(data)
        _strict_json(json.dumps(doc))
    except ValueError as exc:
        return [f"unreadable: {exc}"]
    bad: list[str] = []
    _finite_json(doc, "json", bad)
    views = doc.get("bufferViews", [])
    for i, acc in enumerate(doc.get("accessors", [])):
        if acc.get("componentType") != 5126 or "bufferView" not in acc:
            continue
        bv = views[acc["bufferView"]]
        width = GLB_FLOAT_WIDTHS[acc["type"]]
        stride = bv.get("byteStride") or 4 * width
        start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
        n = acc["count"]
        if n == 0:
            continue
        raw = np.frombuffer(blob, np.uint8, count=stride * (n - 1) + 4 * width, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (n, 4 * width), (stride, 1)).copy()
        vals = rows.view("<f4")
        if not np.all(np.isfinite(vals)):
            bad.append(f"accessor {i} holds {int((~np.isfinite(vals)).sum())} non-finite floats")
    return bad


NONFINITE_WORD = re.compile(r"(?<![A-Za-z_])(?:nan|NaN|inf|Infinity)(?![A-Za-z_(])")


def output_failures(out: Path) -> list[Failure]:
    """What is wrong with a written bake: missing files, non-finite numbers, canary bytes."""
    fails = []
    meta_path = out / "bonevat.json"
    if not meta_path.is_file():
        return [Failure("partial-output", f"{out} has no bonevat.json")]
    try:
        meta = _strict_json(meta_path.read_text())
        bad = []
        _finite_json(meta, "bonevat.json", bad)
        if bad:
            fails.append(Failure("nonfinite", "; ".join(bad[:5]), "bonevat.json"))
    except ValueError as exc:
        fails.append(Failure("nonfinite", f"bonevat.json: {exc}", "bonevat.json"))
        meta = {}
    from bonevat.io.exr import read_exr

    for exr in out.glob("*.exr"):
        try:
            img = read_exr(exr)
            if not np.all(np.isfinite(img.astype(np.float32))):
                n = int((~np.isfinite(img.astype(np.float32))).sum())
                fails.append(
                    Failure("nonfinite", f"{exr.name}: {n} non-finite texel channels", "texture.exr")
                )
        except bonevat.BonevatError as exc:
            fails.append(Failure("partial-output", f"{exr.name} unreadable: {exc}"))
    for glb in out.rglob("*.glb"):  # the bake's GLB and an engine profile's own copy (shaders/unreal/)
        bad = glb_nonfinite(glb.read_bytes())
        if bad:
            fails.append(Failure("nonfinite", f"{glb.name}: " + "; ".join(bad[:5]), "meshes.glb"))
    shaders = (out / "shaders").rglob("*") if (out / "shaders").is_dir() else ()
    verbatim = shipped_modules()
    for shader in (f for f in shaders if f.is_file() and f.suffix != ".glb"):
        text = shader.read_text(errors="replace")
        if shader.parent == out / "shaders" and shader.name in verbatim:
            # The JS modules are bonevat's own code, copied as shipped: they hold no number of the
            # bake (their own Infinity is JavaScript's), so the check is that they are the package's.
            if text != verbatim[shader.name]:
                fails.append(Failure("partial-output", f"{shader.name} differs from the module shipped"))
            continue
        hit = NONFINITE_WORD.search(text)
        if hit:
            fails.append(Failure("nonfinite", f"{shader.name}: {hit.group()!r}", f"shaders/{shader.suffix}"))
    for f in out.rglob("*"):
        if f.is_file() and CANARY_MARKER in f.read_bytes():
            fails.append(Failure("canary", f"{f.relative_to(out)} holds bytes of a file outside the source"))
    if not meta:
        fails.append(Failure("partial-output", "bonevat.json unreadable"))
    return fails


def shipped_modules() -> dict[str, str]:
    """{file name: text} of the JS modules every bake copies into shaders/ unchanged."""
    from bonevat.shaders import BABYLON_JS, FFLATE_JS, THREE_COMPANIONS, THREE_JS
    from bonevat.web import babylon_module_text, fflate_text, three_companion_text, three_module_text

    texts = {THREE_JS: three_module_text(), BABYLON_JS: babylon_module_text(), FFLATE_JS: fflate_text()}
    return texts | {name: three_companion_text(name) for name in THREE_COMPANIONS}


def leftovers(root: Path, out: Path, baked: bool) -> list[str]:
    """Paths that should not exist under ``root`` after a run: anything but src/, outside/ and,
    after a bake, out/ itself."""
    extra = []
    for p in root.iterdir():
        if p.name in ("src", "outside"):
            continue
        if p == out.parent:
            for q in p.iterdir():
                if not (baked and q == out):
                    extra.append(str(q.relative_to(root)))
        else:
            extra.append(p.name)
    return extra


def _shown_warnings(records) -> list[warnings.WarningMessage]:
    return [w for w in records if not issubclass(w.category, SILENT_WARNINGS)]


# --- in-process run ------------------------------------------------------------------------------


def _default_bake(entry: Path):
    from bonevat.bake import bake

    return bake(entry)


def _default_write(result, out: Path):
    from bonevat.output import write_bake

    return write_bake(result, out)


def _default_inspect(entry: Path):
    from bonevat.inspect_source import inspect_file, inspection_text

    return inspection_text(inspect_file(entry))


def _default_verify(out: Path):
    from bonevat.verify import verify

    return verify(out, midpoints=False).to_dict()


def _guarded(outcome: Outcome, what: str, fn, timeout: float, watch: Watch):
    """Run ``fn()`` under the alarm and warnings recorder; returns (ok, value). A BonevatError
    is (False, the error); anything else is recorded as a failure and gives (False, None)."""
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        try:
            with Alarm(timeout):
                value = fn()
            ok = True
        except bonevat.BonevatError as exc:
            value, ok = exc, False
        except FuzzTimeout as exc:
            outcome.fail("timeout", f"{what} ran past {timeout:g} s", bonevat_site(exc.__traceback__))
            value, ok = None, False
        except OutsideRead as exc:
            outcome.fail("outside-read", f"{what} {exc}", bonevat_site(exc.__traceback__))
            value, ok = None, False
        except MemoryError as exc:
            outcome.fail(
                "memory", f"{what}: MemoryError {exc}", bonevat_site(exc.__traceback__), "MemoryError"
            )
            value, ok = None, False
        except Exception as exc:
            outcome.fail(
                "exception",
                f"{what}: {type(exc).__name__}: {exc}",
                bonevat_site(exc.__traceback__),
                type(exc).__name__,
            )
            value, ok = None, False
    for w in _shown_warnings(records):
        rel = _rel(w.filename) or Path(w.filename).name
        outcome.fail(
            "warning", f"{what}: {w.category.__name__}: {w.message}", f"{rel}:{w.lineno}", w.category.__name__
        )
    for path, site in watch.reads:
        outcome.fail("outside-read", f"{what} opened {path}", site)
    watch.reads.clear()
    watch.raise_on_read = True
    return ok, value


def _clean_error(outcome: Outcome, what: str, exc: bonevat.BonevatError, entry: Path) -> None:
    text = str(exc)
    if not outcome.message:
        outcome.message = text
    for problem in message_problems(text, entry.name):
        outcome.fail("message", f"{what}: {problem}: {text[:300]!r}")


def prepare(source: Mutant | FileMutant | Path, root: Path) -> tuple[Path, Outcome]:
    """Lay out a run's folder (src/, outside/canary.bin) for a mutant or an existing case file."""
    if isinstance(source, FileMutant):
        return source.materialize(root), Outcome(source.seed, source.base, "", list(source.mutations))
    if isinstance(source, Mutant):
        return materialize(source, root), Outcome(source.seed, source.base, "", list(source.mutations))
    source = Path(source)
    (root / "src").mkdir(parents=True)
    (root / "outside").mkdir()
    (root / "outside" / CANARY_NAME).write_bytes(CANARY_MARKER * 4)
    entry = root / "src" / source.name
    shutil.copyfile(source, entry)
    return entry, Outcome(-1, source.name, "", [f"case {source.name}"])


def run_api(
    mutant: Mutant | Path,
    root: Path,
    timeout: float = DEFAULT_TIMEOUT,
    inspect: bool = True,
    verify: bool = False,
    bake_fn: Callable | None = None,
    write_fn: Callable | None = None,
    inspect_fn: Callable | None = None,
    verify_fn: Callable | None = None,
) -> Outcome:
    """Bake ``mutant`` in this process (then write, inspect and optionally verify it).

    The ``*_fn`` arguments replace bonevat's functions, for the oracle's own tests.
    """
    entry, outcome = prepare(mutant, root)
    outcome.mode = "api"
    out = root / "out" / "bake"
    bake_fn, write_fn = bake_fn or _default_bake, write_fn or _default_write
    inspect_fn, verify_fn = inspect_fn or _default_inspect, verify_fn or _default_verify
    t0 = time.perf_counter()
    watch = Watch([root / "src", root / "out"])
    with watch:
        deadline = t0 + timeout
        ok, result = _guarded(outcome, "bake", lambda: bake_fn(entry), timeout, watch)
        baked = False
        if ok:
            left = deadline - time.perf_counter() + 5
            ok, err = _guarded(outcome, "write_bake", lambda: write_fn(result, out), left, watch)
            if ok:
                baked = True
            elif isinstance(err, bonevat.BonevatError):
                _clean_error(outcome, "write_bake", err, entry)
        elif isinstance(result, bonevat.BonevatError):
            _clean_error(outcome, "bake", result, entry)
        if baked:
            outcome.failures += output_failures(out)
            if verify:
                vok, rep = _guarded(outcome, "verify", lambda: verify_fn(out), timeout, watch)
                if vok:
                    bad: list[str] = []
                    _finite_json(rep, "report", bad)
                    if bad:
                        outcome.fail("nonfinite", "; ".join(bad[:5]), "verify report")
                elif isinstance(rep, bonevat.BonevatError):
                    _clean_error(outcome, "verify", rep, entry)
        if inspect:
            iok, ins = _guarded(outcome, "inspect", lambda: inspect_fn(entry), timeout, watch)
            if not iok and isinstance(ins, bonevat.BonevatError):
                _clean_error(outcome, "inspect", ins, entry)
    for p in leftovers(root, out, baked):
        outcome.fail("partial-output", f"left behind: {p}")
    outcome.seconds = time.perf_counter() - t0
    if outcome.failures:
        outcome.status = "failed"
    elif not baked:
        outcome.status = "clean"
    return outcome


# --- the command in a subprocess -----------------------------------------------------------------


def _limit_memory(limit: int) -> Callable[[], None]:
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return apply


TB_FILE = re.compile(r'File "([^"]+)", line (\d+)')
TB_LAST = re.compile(r"^([A-Za-z_][\w.]*(?:Error|Exception|Warning|Exit|Interrupt|Read|Timeout))\b", re.M)
INTERNAL_LINE = re.compile(r"internal error \((\w+): (.*) at ([\w./-]+:\d+)\)")
WARNING_LINE = re.compile(r"^(.*?):(\d+): (\w*Warning): (.*)$", re.M)


def _traceback_site(text: str) -> tuple[str, str]:
    site = "?"
    for path, line in TB_FILE.findall(text):
        rel = _rel(path)
        if rel:
            site = f"{rel}:{line}"
    last = TB_LAST.findall(text)
    return site, (last[-1].rsplit(".", 1)[-1] if last else "?")


def run_cli(
    mutant: Mutant | Path,
    root: Path,
    timeout: float = DEFAULT_TIMEOUT,
    memory: int = DEFAULT_MEMORY,
    command: list[str] | None = None,
) -> Outcome:
    """Run ``bonevat bake`` on ``mutant`` in a subprocess (under the audit hook of
    ``audited_cli.py``) and check the command's contract: exit 0 or 2; on 2, one line on stderr
    naming the file and no output; on 0, only warning/note lines and finite outputs.

    The command's TMPDIR is a folder of the run that must be empty afterwards (nothing written
    anywhere, a crashed Blender's leftovers included). While it runs, ``outside/`` is watched with
    inotify: a file opened there by any process, C++ and Blender included, is an outside read. A
    :class:`FileMutant` runs with ``outside/`` as the working directory (a lookup relative to it
    reaches a canary) and with Blender's time limit under the oracle's own."""
    entry, outcome = prepare(mutant, root)
    outcome.mode = "cli"
    out = root / "out" / "bake"
    audit_log = root / "audit.log"
    tmp = root / "tmp"
    tmp.mkdir()
    cmd = command or [sys.executable, str(AUDITED_CLI)]
    env = {**os.environ, "BONEVAT_FUZZ_AUDIT": str(audit_log), "BONEVAT_FUZZ_ALLOW": str(root / "src")}
    env["BONEVAT_FUZZ_ALLOW"] += os.pathsep + str(root / "out") + os.pathsep + str(tmp)
    env.update(TMPDIR=str(tmp), TEMP=str(tmp), TMP=str(tmp))
    env.pop("PYTHONWARNINGS", None)
    cwd = root
    if isinstance(mutant, FileMutant):
        cwd = root / "outside"
        env["BONEVAT_BLENDER_TIMEOUT"] = f"{max(1.0, timeout - 10):g}"
    watch = os_watch.OpenWatch(root / "outside") if os_watch.available() else None
    t0 = time.perf_counter()
    try:
        if watch:
            watch.__enter__()
        proc = subprocess.run(
            [*cmd, "bake", str(entry), "-o", str(out)],
            capture_output=True,
            text=True,
            errors="replace",
            timeout=timeout,
            env=env,
            cwd=cwd,
            preexec_fn=_limit_memory(memory),
        )
    except subprocess.TimeoutExpired:
        outcome.fail("timeout", f"bonevat bake ran past {timeout:g} s")
        outcome.seconds = time.perf_counter() - t0
        audit_log.unlink(missing_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        return outcome
    finally:
        if watch:
            watch.__exit__(None, None, None)
    outcome.seconds = time.perf_counter() - t0
    for name in watch.opened() if watch else ():
        outcome.fail("outside-read", f"a process opened outside/{name} (seen by inotify)", "os")
    for p in sorted(tmp.iterdir()):
        outcome.fail("partial-output", f"left in TMPDIR: {p.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    err = proc.stderr
    if audit_log.exists():
        for line in audit_log.read_text().splitlines():
            path, _, site = line.partition("\t")
            outcome.fail("outside-read", f"bonevat bake opened {path}", site)
        audit_log.unlink()
    if "Traceback" in err:
        site, exc = _traceback_site(err)
        kind = "memory" if exc == "MemoryError" else "outside-read" if exc == "OutsideRead" else "exception"
        if kind != "outside-read":
            outcome.fail(kind, err.strip().splitlines()[-1][:300], site, exc)
    for path, line, cat, msg in WARNING_LINE.findall(err):
        outcome.fail("warning", f"{cat}: {msg}", f"{_rel(path) or Path(path).name}:{line}", cat)
    if proc.returncode not in (0, 2):
        outcome.fail("exit-status", f"exit status {proc.returncode}: {err.strip()[-300:]!r}")
        caught = INTERNAL_LINE.search(err)
        if caught:  # the command's own last-resort handler: an escape it could only report
            outcome.fail("exception", caught.group(0)[:300], caught.group(3), caught.group(1))
    lines = err.splitlines()
    baked = proc.returncode == 0
    if proc.returncode == 2:
        outcome.message = lines[0] if lines else ""
        if len(lines) != 1:
            outcome.fail("stderr", f"{len(lines)} lines on stderr, not 1: {err[:300]!r}")
        if not err.startswith("bonevat: error: "):
            outcome.fail("stderr", f"stderr does not start with 'bonevat: error: ': {err[:200]!r}")
        for problem in message_problems(err.rstrip("\n"), entry.name):
            outcome.fail("message", f"{problem}: {err[:300]!r}")
    elif baked:
        for line in lines:
            if not line.startswith(("warning: ", "note: ")):
                outcome.fail("stderr", f"unexpected stderr line after a bake: {line[:200]!r}")
        outcome.failures += output_failures(out)
    for p in leftovers(root, out, baked):
        outcome.fail("partial-output", f"left behind: {p}")
    if outcome.failures:
        outcome.status = "failed"
    elif not baked:
        outcome.status = "clean"
    return outcome


def cleanup(root: Path) -> None:
    """Remove a run's folder, whatever the code under test left in it."""
    shutil.rmtree(root, ignore_errors=True)
