"""The base of every error a user can cause and fix (a bad file, argument, house or episode):
the CLI's main catches `UserError` once and prints its message as one line (exit code 2).
Anything else is a bug and keeps its traceback."""

from __future__ import annotations


class UserError(ValueError):
    """A problem with the user's input; the message names the file, key or value and what is wrong."""

    def line(self, prog: str) -> str:
        """The one line a command prints for it: "PROG: message" with whitespace collapsed."""
        return f"{prog}: {' '.join(str(self).split())}"


class OutputError(UserError):
    """An output directory or file that cannot be written."""

    @classmethod
    def of(cls, path: object, e: OSError) -> OutputError:
        return cls(f"cannot write to {path}: {e.strerror or e}")
