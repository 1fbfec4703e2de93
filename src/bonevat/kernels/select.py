"""The candidates of :class:`bonevat.streaming.SampleStats`: a chunk's samples above a floor, in
their order, as ``values[values > floor]`` gives them, in one pass over the chunk (numpy's mask and
compaction take three), for verify's chunks of millions of errors."""

from __future__ import annotations

from bonevat.jit import kernel


@kernel
def copy_above(values, floor, start, out, end):
    """Copy values[i] > floor for i from start, in order, into out from end, until out is full;
    (the next i to read, the new end). NaN is never above a floor, as with numpy's comparison."""
    i = start
    while i < values.shape[0] and end < out.shape[0]:
        x = values[i]
        if x > floor:
            out[end] = x
            end += 1
        i += 1
    return i, end
