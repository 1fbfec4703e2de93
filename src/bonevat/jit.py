"""How bonevat compiles its numba kernels, where it caches them, and when it uses them.

The numpy code elsewhere in the package is the specification; each kernel built with :func:`kernel`
(in :mod:`bonevat.kernels`) is an equivalent of one numpy function, tested against it.

**When.** Compiled kernels pay only where the work is large: numba takes about 0.5–0.8 s of CPU to
import and 0.05–0.2 s per kernel to load from its cache (seconds per kernel to compile the first
time), while a small bake (CesiumMan: 3,273 vertices × 61 frames) spends well under a second in the
numpy paths altogether. :func:`kernel` therefore makes a :class:`LazyKernel`: importing a module of
kernels does not import numba, its first call does, so a bake that stays on the numpy paths never
imports it (tests/test_jit.py). So each caller asks :func:`use_kernels` with its own work (vertex-frames
or bone-frames), and :func:`bonevat.bake.bake` decides once for a whole bake from its size
(:func:`kernels_for`); ``BONEVAT_KERNELS=1`` or ``0`` forces either path. The choice is made at
the call, explicitly: no implementation is swapped into a registry.

**Cache.** Every kernel is compiled with ``cache=True``. numba 0.68.1 (numba/core/caching.py,
``FunctionCache._locator_classes``) writes the machine code to the first of: ``NUMBA_CACHE_DIR``
when set (``UserProvidedCacheLocator``); the ``__pycache__`` folder beside the kernel's module,
i.e. ``site-packages/bonevat/kernels/__pycache__/*.nbi`` (index) and ``*.nbc`` (code), when
writable (``InTreeCacheLocator``); else the user's cache folder, ``~/.cache/numba`` on Linux
(``UserWideCacheLocator``).

**Stale caches.** numba detects them itself, per module (numba/core/caching.py, ``IndexDataCacheFile``):
an index written by another numba version is ignored (``_load_index`` compares ``numba.__version__``);
an index whose source stamp is not the module file's — a SHA-256 of its contents
(``_SourceFileBackedLocatorMixin.get_source_stamp``, ``_hash_source_file``) — is ignored, so any
edit of a kernel's module recompiles every kernel in it; and each entry is keyed by the argument
types, the target machine (``codegen.magic_tuple()``: triple, CPU name and features, so a cache
copied to another CPU is not used) and a hash of the function's bytecode (``_index_key``). What it
does not see is a change in *another* module that a kernel reads at compile time, so a kernel here
calls only kernels and reads only constants of its own module, and receives everything else as
arguments. Nor does the key hold the compile options (:data:`OPTIONS`, read from this module): a
change of them must come with a change of every kernel module's source (as this one's
``error_model`` came with changes to each module that divides), or a cache built under the old
options keeps being loaded.

**Warm-up.** ``python -m bonevat.jit`` compiles (or loads) every kernel by baking the embedded
demo creature with the kernels forced on, so a fresh install can pay the compilation once, at
install time, rather than in its first large bake.
"""

from __future__ import annotations

import contextlib
import contextvars
import os

#: numba's options for every kernel: cached on disk (a later process loads it instead of
#: compiling), free of the GIL (callers may run kernels in threads), IEEE-exact (no fastmath:
#: no reassociation and no fused multiply-adds, so a kernel that performs the numpy path's
#: operations in its order gives its bits), and numpy's error model: a division by zero gives
#: IEEE's inf or nan, as the numpy specification's does, instead of raising — numba's default
#: ("python") tests every divisor, which keeps a loop holding a division from vectorising (the dqs
#: decoder measured 2.5× faster with this model alone)
OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}

#: Work (vertex-frames for a skinner, bone-frames for a pose) from which a call outside a bake uses
#: the compiled kernels, and a bake whose estimate (vertices × frames) reaches it uses them
#: throughout: about the work whose numpy cost exceeds numba's import and cache loading.
MIN_WORK = 2_000_000

#: A kernel's first call loads its cached machine code with :func:`load_cached` (False: numba's own
#: load, which first refreshes its typing and target contexts; tests).
FAST_LOAD = True

_DECIDED: contextvars.ContextVar[bool | None] = contextvars.ContextVar("bonevat_kernels", default=None)


class LazyKernel:
    """A kernel whose numba dispatcher is made on its first call, so that importing a module of
    kernels does not import numba (about 0.8 s): a bake below :data:`MIN_WORK` never imports it.
    Calling it calls the dispatcher; :attr:`dispatcher` makes and returns it."""

    def __init__(self, fn, options: dict):
        self.py_func = fn
        self.options = options
        self._dispatcher = None
        self._loaded = False  # whether the first call tried load_cached
        self.__name__ = fn.__name__
        self.__qualname__ = fn.__qualname__
        self.__doc__ = fn.__doc__
        self.__module__ = fn.__module__

    @property
    def dispatcher(self):
        if self._dispatcher is None:
            # a kernel calling another compiles against its dispatcher: numba resolves the callee from
            # the module's globals when it compiles the caller (at its first call, after this), so
            # every lazy kernel of the module gets its dispatcher now (made, not compiled) and the
            # module's names are rebound to them (calling either does the same)
            # (a kernel imported from another module goes through its own property, which rebinds
            # that module's names: made here alone, it would compile against lazy kernels it cannot type)
            names = self.py_func.__globals__
            for name, value in list(names.items()):
                if isinstance(value, LazyKernel):
                    if value.py_func.__globals__ is names:
                        value._make()
                        names[name] = value._dispatcher
                    else:
                        names[name] = value.dispatcher
            self._make()
        return self._dispatcher

    def _make(self) -> None:
        if self._dispatcher is None:
            import numba

            self._dispatcher = numba.njit(**OPTIONS, **self.options)(self.py_func)

    def __call__(self, *args):
        dispatcher = self.dispatcher
        if not self._loaded:
            self._loaded = True
            if FAST_LOAD:
                load_cached(dispatcher, args)
        return dispatcher(*args)

    def __repr__(self) -> str:
        return f"<bonevat kernel {self.__module__}.{self.__qualname__}>"


def load_cached(dispatcher, args) -> bool:
    """Load ``dispatcher``'s machine code for ``args`` from numba's cache without numba's context
    refresh; False where the cache has none (numba's own call then compiles it, refresh and all).

    numba 0.68.1 (numba/core/dispatcher.py, ``Dispatcher.compile``) loads a cached overload through
    ``Cache.load_overload`` (numba/core/caching.py), which first calls ``target_context.refresh()``:
    ``CPUContext.load_additional_registries`` (numba/core/cpu.py) imports and installs every
    implementation numba has (numba.np.linalg's import of scipy.linalg.cython_blas among them) and
    the typing context reloads its registries, for typing and lowering that loaded machine code
    never does: a cached kernel's first call measured 0.54–0.60 s of CPU through numba's load
    against 0.10 s through this one (process time, after numba's import; load average ~3). The
    loaded code needs the NRT's symbols alone (``rtsys.initialize``); the rest is numba's own
    ``_load_overload`` (index key, rebuild, ``reload_init``) and what ``Dispatcher.compile`` does
    with a hit. A compile (a cache miss, or a later call with other argument types) refreshes the
    contexts itself (``CompilerBase.__init__``, numba/core/compiler.py)."""
    from numba.core import compiler_lock
    from numba.core.runtime import nrt

    cache = getattr(dispatcher, "_cache", None)
    if not (hasattr(cache, "_load_overload") and hasattr(dispatcher, "_cache_hits")):
        return False  # a numba without these (checked against 0.68.1): numba's own load
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    ctx = dispatcher.targetctx
    with compiler_lock.global_compiler_lock:  # another thread's first call may be loading it too
        if sig in dispatcher.overloads:
            return True
        nrt.rtsys.initialize(ctx)  # the one part of the refresh the loaded code calls into
        cres = cache._load_overload(sig, ctx)
        if cres is None or cres.objectmode:
            return False
        ctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
        dispatcher.add_overload(cres)
        dispatcher._cache_hits[sig] += 1
    return True


def kernel(fn=None, **options):
    """numba.njit with :data:`OPTIONS` (and any of numba's ``options``), as a decorator: a
    :class:`LazyKernel`, so numba is imported at a kernel's first call, not with its module."""
    if fn is None:
        return lambda f: LazyKernel(f, options)
    return LazyKernel(fn, options)


def forced() -> bool | None:
    """True or False where ``BONEVAT_KERNELS`` is 1 or 0, else None."""
    value = os.environ.get("BONEVAT_KERNELS", "").strip()
    return {"1": True, "0": False}.get(value)


def use_kernels(work: int) -> bool:
    """Whether a call of ``work`` vertex-frames or bone-frames takes its compiled kernel: as
    ``BONEVAT_KERNELS`` forces, else as the enclosing :func:`kernels_for` decided, else when
    ``work`` reaches :data:`MIN_WORK`."""
    f = forced()
    if f is not None:
        return f
    decided = _DECIDED.get()
    return decided if decided is not None else work >= MIN_WORK


@contextlib.contextmanager
def kernels_for(work: int):
    """Within this block every :func:`use_kernels` answers as for ``work`` (a bake's estimate), so
    one bake takes one path throughout."""
    token = _DECIDED.set(use_kernels(work))
    try:
        yield
    finally:
        _DECIDED.reset(token)


def warm_up() -> None:
    """Compile, or load from the cache, every kernel a bake and verify use: bake the demo creature
    in each mode with the kernels forced on, and verify each bake. `.ci/run` calls it before the
    suite, so no test's time limit includes numba compiling its kernels."""
    import tempfile
    from pathlib import Path

    from bonevat.bake import BakeOptions, bake
    from bonevat.demo import creature_glb
    from bonevat.output import write_bake
    from bonevat.verify import verify

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "creature.glb"
        path.write_bytes(creature_glb())
        token = _DECIDED.set(True)
        try:
            for mode in ("lbs", "dqs", "matrix"):
                folder = Path(tmp) / mode
                write_bake(bake(path, BakeOptions(mode=mode)), folder)
                verify(folder, path)
        finally:
            _DECIDED.reset(token)


if __name__ == "__main__":
    warm_up()
