"""SIGINT and SIGTERM as an exception that cannot be lost.

Python runs a signal handler between two bytecodes of the main thread, wherever it is.
When that is inside a gc callback (distributed registers some), a ``__del__`` or a weakref
callback, the exception the handler raises is printed as "Exception ignored" and dropped:
the run would go on and end as if nothing happened. So the handler records the signal as
well as raising it, and :func:`check` raises it again at points where an exception cannot
be swallowed: the end of an output transaction, the end of each frame of a series.
"""
from __future__ import annotations

from typing import NoReturn


class Interrupted(BaseException):
    """SIGINT or SIGTERM (``signum``), raised past everything that catches ``Exception``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


_RECORD: dict[str, int | None] = {"signum": None}


def interrupt(signum: int) -> NoReturn:
    """Record ``signum`` and raise :class:`Interrupted` (from a signal handler)."""
    _RECORD["signum"] = signum
    raise Interrupted(signum)


def pending() -> int | None:
    """The signal recorded by :func:`interrupt` since the last :func:`clear`, or None."""
    return _RECORD["signum"]


def check() -> None:
    """Raise :class:`Interrupted` again if a signal was recorded (its first raise may have been lost).

    Cheap enough to call once per frame, per image or per output.

    Raises
    ------
    Interrupted
        When :func:`interrupt` ran since the last :func:`clear`.
    """
    signum = _RECORD["signum"]
    if signum is not None:
        raise Interrupted(signum)


def clear() -> None:
    """Forget the recorded signal (a command starts, or has been reported as interrupted)."""
    _RECORD["signum"] = None
