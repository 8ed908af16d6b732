"""Errors that reach the user as one-paragraph messages (no traceback)."""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input or environment; the message says the fix."""
