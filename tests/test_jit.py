"""bonevat.jit: numba stays unimported until a kernel runs, and kernels divide as numpy divides.

Importing a module of kernels makes only :class:`bonevat.jit.LazyKernel` objects, so a bake below
``MIN_WORK`` (CesiumMan) never imports numba (about 0.8 s of a first bake). Kernels compile with
numba's "numpy" error model: a division by zero gives IEEE's inf or nan, as the numpy specification
does, rather than raising ZeroDivisionError; the dqs decoder of zero texels (a zero quaternion, so
1 / √0) is then the specification's, nan for nan, bit for bit.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from bonevat.decode import SPEC_SKINNERS
from bonevat.decode.compiled import COMPILED_SKINNERS

ASSETS = Path(__file__).parent / "assets"


def _fresh(code: str) -> str:
    env = {**os.environ, "BONEVAT_KERNELS": ""}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_importing_the_kernels_and_a_small_bake_leave_numba_unimported(tmp_path):
    code = (
        "import sys\n"
        "import bonevat.bake, bonevat.decode, bonevat.verify, bonevat.verify_kernel\n"
        "import bonevat.kernels.pose, bonevat.kernels.skin, bonevat.kernels.texels\n"
        "from bonevat.bake import bake\n"
        "imported = 'numba' in sys.modules\n"
        f"bake({str(ASSETS / 'CesiumMan.glb')!r})\n"
        "print(imported, 'numba' in sys.modules)\n"
    )
    assert _fresh(code) == "False False"


def test_a_kernel_imports_numba_at_its_first_call():
    code = (
        "import sys, numpy as np\n"
        "from bonevat.decode.compiled import skin_dqs_compiled\n"
        "before = 'numba' in sys.modules\n"
        "t = np.zeros((1, 2, 2, 4), np.float32); t[..., 0, 3] = 1\n"
        "skin_dqs_compiled(np.ones((3, 3), np.float32), None, np.zeros((3, 1), int), np.ones((3, 1)), t)\n"
        "print(before, 'numba' in sys.modules)\n"
    )
    assert _fresh(code) == "False True"


def test_a_division_by_zero_in_a_kernel_gives_what_numpy_gives():
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(5, 3)).astype(np.float32)
    nrm = pos / np.linalg.norm(pos, axis=1, keepdims=True)
    bones = np.zeros((5, 2), np.int64)
    weights = np.full((5, 2), 0.5, np.float32)
    texels = np.zeros((3, 1, 2, 4), np.float32)  # a zero quaternion at every frame
    with np.errstate(divide="ignore", invalid="ignore"):
        want = SPEC_SKINNERS["dqs"](pos, nrm, bones, weights, texels, None)
    got = COMPILED_SKINNERS["dqs"](pos, nrm, bones, weights, texels, None)
    assert not np.isfinite(want[0]).any()
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_a_kernel_imported_from_another_module_compiles_after_its_importers_first_call(tmp_path):
    """A module of kernels importing another module's kernel: its own first call makes its names
    dispatchers, the imported one included, which must then compile against dispatchers of its own
    module too (bonevat.decode.compiled imports bonevat.kernels.linear's linear_kernel; a dqs decode
    before any lbs one in a process with no cache used to fail typing the lbs kernel)."""
    (tmp_path / "inner_kernels.py").write_text(
        "from bonevat.jit import kernel\n\n"
        "@kernel\ndef twice(x):\n    return x + x\n\n"
        "@kernel\ndef outer(x):\n    return twice(x) + 1.0\n"
    )
    (tmp_path / "outer_kernels.py").write_text(
        "from bonevat.jit import kernel\nfrom inner_kernels import outer\n\n"
        "@kernel\ndef own(x):\n    return x * 3.0\n\n"
        "def both(x):\n    return own(x), outer(x)\n"
    )
    code = (
        f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\n"
        "import outer_kernels\nprint(outer_kernels.both(2.0))\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "(6.0, 5.0)"


def test_a_cached_kernel_loads_without_numbas_context_refresh(tmp_path):
    """A kernel's first call loads its cached machine code (bonevat.jit.load_cached) with no refresh
    of numba's contexts: the refresh's imports (numba.np.polynomial) stay out, the overload counts as
    a cache hit, and the result is the one numba's own load gives (FAST_LOAD False), bit for bit: the
    same machine code, loaded either way. The kernel allocates its result (numba's runtime, which the
    loaded code calls into)."""
    (tmp_path / "cached_kernels.py").write_text(
        "import numpy as np\nfrom bonevat.jit import kernel\n\n"
        "@kernel\ndef roots(x):\n"
        "    out = np.empty(len(x))\n"
        "    for i in range(len(x)):\n"
        "        out[i] = np.sqrt(x[i]) / 3.0\n"
        "    return out\n"
    )
    code = (
        f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\n"
        "import numpy as np\nimport bonevat.jit as jit\n"
        "jit.FAST_LOAD = {fast}\n"
        "from cached_kernels import roots\n"
        "out = roots(np.linspace(0.0, 7.0, 11))\n"
        "hits = sum(roots.dispatcher.stats.cache_hits.values())\n"
        "refreshed = 'numba.np.polynomial.polynomial_core' in sys.modules\n"
        "print(out.tobytes().hex(), hits, refreshed)\n"
    )
    compiled = _fresh(code.replace("{fast}", "False")).split()  # compiled and cached
    numba_load = _fresh(code.replace("{fast}", "False")).split()
    fast_load = _fresh(code.replace("{fast}", "True")).split()
    assert compiled[0] == numba_load[0] == fast_load[0]
    assert compiled[1:] == ["0", "True"]
    assert numba_load[1:] == ["1", "True"]
    assert fast_load[1:] == ["1", "False"]
