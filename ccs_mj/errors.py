"""Errors that reach the user as one-paragraph messages (no traceback)."""

from __future__ import annotations


class UserError(Exception):
    """An error caused by the user's input or environment; the message says the fix."""


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file, key and problem."""


def seed_arg(text: str) -> int:
    """argparse type for ``--seed``: a non-negative integer (numpy's generators refuse negatives)."""
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {v}")
    return v
