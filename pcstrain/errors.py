"""The one exception type for user-facing errors.

Anything a user can fix (a missing file, a malformed key, a board that was never
found) raises :class:`InputError` with a one-line message naming the culprit. The
CLI prints that line and exits non-zero; any other exception is a bug.
"""


class InputError(ValueError):
    """Bad input: the message is one line that names the offending file or value."""
