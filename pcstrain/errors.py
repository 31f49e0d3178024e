"""The one exception type for user-facing errors.

Anything a user can fix (a missing file, a malformed key, a board that was never
found) raises :class:`InputError` with a one-line message naming the culprit. A
parameter of the API is named in backticks ("`subset` 4: must be an odd number >= 5");
the CLI prints the line with each such name as its flag (--subset) and exits non-zero;
any other exception is a bug.
"""


class InputError(ValueError):
    """Bad input: the message is one line that names the offending file or value."""
