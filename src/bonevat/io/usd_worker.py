"""The process every USD file is read in: ``python -m bonevat.io.usd_worker`` (:mod:`bonevat.io.usd_open`).

It reads one JSON request on stdin::

    {"source": "<the USD file>", "call": "<module>:<function>", "args": [...], "contain": "landlock"}

imports Pixar's USD and the function's module, limits USD to one thread, loads what USD loads on
first use, and, with ``"contain": "landlock"``, confines itself with Linux Landlock
(:mod:`bonevat.io.landlock`) before the source is opened, to reading the USD layers of the
source's folder (every regular file below it whose suffix is a USD file format's) and the
packages of bonevat and numpy: from then on the kernel refuses any other open, whatever path USD
resolves (sublayers, references, payloads, package-internal layers, value clips, search paths,
symlinks, FIFOs and device nodes alike), and nothing can be written. USD's threads start only
after that, and inherit it. It then calls ``function(source, *args)``, which must read
everything it needs while the stage is open (the result is plain data: numpy arrays and
bonevat's model classes), and writes one pickled reply on the stdout it was started with::

    ("ok", result, layer suffixes) | ("input", problem, fix) | ("usd", problem) | ("bug", text, traceback)

An asset USD reports it could not open (:func:`failed_opens`) makes an "input" reply. Anything
USD or Python prints while it runs goes to stderr, which the caller keeps to itself. A crash or a
hang ends the process without a reply; the caller turns that into one line.

``"contain": "none"`` runs the same without Landlock (where the kernel has none).
"""

from __future__ import annotations

import importlib
import json
import os
import pickle
import re
import sys
import traceback

#: Most directory entries walked below the source's folder to list its USD layers; past this
#: the whole folder is made readable instead (see :func:`layer_files`).
MAX_ENTRIES = 100_000


def layer_files(folder: str, suffixes: tuple[str, ...]) -> list[str] | None:
    """The regular files below ``folder`` (symlinks not followed) whose suffix is one of
    ``suffixes`` (lower case, with the dot); None past :data:`MAX_ENTRIES` entries."""
    found, seen, todo = [], 0, [folder]
    while todo:
        try:
            entries = os.scandir(todo.pop())
        except OSError:
            continue
        with entries:
            for entry in entries:
                seen += 1
                if seen > MAX_ENTRIES:
                    return None
                try:
                    if entry.is_dir(follow_symlinks=False):
                        todo.append(entry.path)
                    elif entry.is_file(follow_symlinks=False) and entry.name.lower().endswith(suffixes):
                        found.append(entry.path)
                except OSError:
                    continue
    return found


def _warm_up(pxr) -> None:
    """Load what USD loads on first use (its plugins, schema registry, file formats, resolver,
    diagnostics), so that nothing but the source's layers is read after confinement."""
    for plugin in pxr.Plug.Registry().GetAllPlugins():
        if not plugin.isLoaded:
            plugin.Load()
    stage = pxr.Usd.Stage.CreateInMemory()
    skel = pxr.UsdSkel.Skeleton.Define(stage, "/R/S")
    pxr.UsdSkel.Root.Define(stage, "/R")
    pxr.UsdSkel.Cache().Populate(pxr.UsdSkel.Root(stage.GetPrimAtPath("/R")), pxr.Usd.PrimDefaultPredicate)
    pxr.UsdGeom.XformCache().GetLocalToWorldTransform(skel.GetPrim())
    pxr.Ar.GetResolver().CreateDefaultContext()
    for ext in pxr.Sdf.FileFormat.FindAllFileFormatExtensions():
        pxr.Sdf.FileFormat.FindByExtension(ext)
    del pxr.UsdUtils.CoalescingDiagnosticDelegate().TakeUncoalescedDiagnostics()[:]


#: Modules a reading function might import late from the standard library: imported before
#: the worker is confined, since the standard library's folder holds site-packages (and so USD's
#: own layers) and is not made readable.
STDLIB_PRELOAD = ("importlib.util", "hashlib", "json", "math", "copy", "dataclasses", "struct", "zlib")


def code_folders(suffixes: tuple[str, ...]) -> list[str]:
    """The package folders of bonevat and numpy, which the worker may go on reading (a reading
    function may import from them late; Python lists a package's folder to import from it).
    Raises RuntimeError if one holds a file with a USD suffix, which USD could then open."""
    import numpy

    import bonevat

    roots = [os.path.dirname(os.path.realpath(m.__file__)) for m in (bonevat, numpy)]
    for root in roots:
        found = layer_files(root, suffixes)
        if found is None or found:
            raise RuntimeError(f"{root} holds USD layers; the USD worker cannot be confined")
    return roots


def layer_suffixes(pxr) -> tuple[str, ...]:
    """The suffixes (lower case, with the dot) of every file format USD has, in order."""
    return tuple(sorted(f".{e.lower()}" for e in pxr.Sdf.FileFormat.FindAllFileFormatExtensions()))


def confine(source: str) -> None:
    """Confine this process to reading the USD layers of ``source``'s folder (Landlock), and
    the packages of :func:`code_folders`."""
    import pxr

    from bonevat.io import landlock

    folder = os.path.dirname(os.path.realpath(source))
    suffixes = layer_suffixes(pxr)
    files = layer_files(folder, suffixes)
    code = code_folders(suffixes)
    for name in STDLIB_PRELOAD:
        importlib.import_module(name)
    if landlock.thread_count() != 1:
        raise RuntimeError("the USD worker must be confined while it has one thread")
    if files is None:
        landlock.restrict_to_files([], beneath=[folder, *code], listable=code)
    else:
        landlock.restrict_to_files(files, beneath=code, listable=code)


def _reply(kind: str, *rest) -> tuple:
    return (kind, *rest)


def serve(request: dict) -> tuple:
    """Run one request in this process; the reply tuple."""
    import pxr
    from pxr import Ar, Gf, Pcp, Plug, Sdf, Tf, Usd, UsdGeom, UsdSkel, UsdUtils, Work  # noqa: F401

    from bonevat.errors import InputError

    module_name, _, function_name = request["call"].partition(":")
    function = getattr(importlib.import_module(module_name), function_name)
    for name in ("bonevat.io.usd_open", "bonevat.io.usd_reader"):
        importlib.import_module(name)
    source = request["source"]
    # one thread until confined: threads started before it would keep every right
    Work.SetConcurrencyLimit(1)
    Ar.DefaultResolver.SetDefaultSearchPath([])
    _warm_up(pxr)
    if request.get("contain") == "landlock":
        confine(source)
    Work.SetConcurrencyLimitArgument(0)  # threads started from here on inherit the confinement
    watch = UsdUtils.CoalescingDiagnosticDelegate()
    try:
        result = function(source, *request.get("args", []))
        failed = failed_opens(watch.TakeUncoalescedDiagnostics())
        if failed:
            return _reply("input", f"USD could not open an asset it names: {failed[0]}", None)
        return _reply("ok", result, layer_suffixes(pxr))
    except InputError as exc:
        return _reply("input", exc.problem, exc.fix)
    except (Tf.ErrorException, UnicodeError) as exc:
        return _reply("usd", usd_problem(exc))
    except MemoryError:
        return _reply("usd", "needs more memory than this machine has")


#: How USD begins a diagnostic about an asset it could not open (a value clip, its manifest, a
#: layer opened outside composition); composition's own failures are refused by
#: :func:`bonevat.io.usd_open.check_composed`.
FAILED_OPEN = re.compile(r"^(Unable to open|Could not open|Failed to open|Could not load|Cannot open)", re.I)


def failed_opens(diagnostics) -> list[str]:
    """The commentaries of ``diagnostics`` that say an asset could not be opened: USD goes on
    without it (a value clip's values then fall back), bonevat refuses the file instead."""
    return [str(d.commentary) for d in diagnostics if FAILED_OPEN.match(str(d.commentary))]


def usd_problem(exc: BaseException) -> str:
    """One line for an exception USD raised (a Tf.ErrorException's text is a list of C++ sites
    with the reason quoted; its bytes need not be UTF-8)."""
    if isinstance(exc, UnicodeError):
        return "is not a readable USD file (USD's error about it holds bytes that are not UTF-8)"
    found = re.findall(r": '([^']*)'", str(exc))
    text = found[0] if found else (str(exc).strip().splitlines() or ["unreadable"])[0]
    return f"is not a readable USD file ({text})"


def main() -> int:
    reply_fd = os.dup(1)
    os.dup2(2, 1)  # what USD prints on stdout joins stderr, which the caller keeps
    try:
        reply = serve(json.load(sys.stdin))
    except Exception as exc:
        reply = _reply("bug", f"{type(exc).__name__}: {exc}", traceback.format_exc())
    try:
        data = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        data = pickle.dumps(_reply("bug", f"the reply cannot be pickled ({exc})", ""))
    with os.fdopen(reply_fd, "wb") as out:
        out.write(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
