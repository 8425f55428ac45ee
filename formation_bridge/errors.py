"""Exception types shared by every layer.

`InputError` is what the CLI turns into exit code 2 and one line on stderr: it must name
what is wrong (file, key, value). Everything else that escapes is a failed run (exit 1).
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: a file, key or value that cannot be used.

    ``source`` is the file (or flag) the value came from, ``key`` the dotted path to it;
    either may be empty. ``str(err)`` is the single line the CLI prints.
    """

    def __init__(self, message: str, *, source: str = "", key: str = "") -> None:
        self.message = message
        self.source = source
        self.key = key
        super().__init__(self.line())

    def line(self) -> str:
        parts = [p for p in (self.source, self.key) if p]
        return ": ".join([*parts, self.message])


class NotImplementedYet(RuntimeError):
    """A subcommand or feature that is planned but not built (CLI exit code 1)."""
