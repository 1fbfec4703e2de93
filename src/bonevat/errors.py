"""One exception root; the CLI turns :class:`InputError` into one line and exit status 2."""

from __future__ import annotations

from dataclasses import dataclass, field


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped, so that an error naming
    a file or an object from the file is always one line on the terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


#: Longest problem an error states; a name from the file can be any length.
MAX_PROBLEM = 400


def shorten(text: str, limit: int = MAX_PROBLEM) -> str:
    """``text`` cut to ``limit`` characters, keeping its start and end (where the problem is)."""
    if len(text) <= limit:
        return text
    keep = (limit - 5) // 2
    return f"{text[:keep]} ... {text[-keep:]}"


class BonevatError(Exception):
    """Root of every error bonevat raises on purpose."""


class InputError(BonevatError):
    """An input that cannot be baked: names the file and the problem (and the fix, if any)."""

    def __init__(self, path: object, problem: str, fix: str | None = None):
        self.path = one_line(str(path))
        self.problem = shorten(one_line(problem))
        self.fix = None if fix is None else one_line(fix)
        text = f"{self.path}: {self.problem}"
        if fix:
            text += f" ({fix})"
        super().__init__(text)


@dataclass(frozen=True)
class BakeWarning:
    """A loss that was tolerated, with the quantity that was lost (or, with ``loss=False``, a note).

    code : short stable identifier, e.g. ``"dropped-influences"``
    message : one human sentence that states how much was lost
    amount : the headline quantity (scene units, weight, count), for JSON consumers
    """

    code: str
    message: str
    amount: float = 0.0
    details: dict = field(default_factory=dict, compare=False)
    #: False for a note: a choice made for the user (such as float32 over float16) that lost nothing
    loss: bool = True

    def __str__(self) -> str:
        return self.message
