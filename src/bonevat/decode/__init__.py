"""The decoder (its modules: :mod:`bonevat.decode.spec`)."""

from bonevat.decode.spec import *  # noqa: F403
from bonevat.decode.spec import _affine_table  # noqa: F401
