"""How bonevat compiles its numba kernels: one decorator, so every kernel is cached and built alike.

The numpy code elsewhere in the package is the specification; each kernel built with :func:`kernel`
is an equivalent of one numpy function, tested against it.
"""

from __future__ import annotations

import functools

import numba

#: every compiled kernel: cached on disk (a later process loads it instead of compiling), free of the
#: GIL (callers may run kernels in threads), and IEEE-exact (no fastmath: kernels match the numpy
#: specification to a bound derived from the same float operations)
kernel = functools.partial(numba.njit, cache=True, nogil=True, fastmath=False)
