"""The CLI's own error type (``twin.cli.main`` turns it into one line and exit code 2)."""

from __future__ import annotations


class UserError(Exception):
    """A problem with what the user asked for (one-line message, exit code 2)."""
