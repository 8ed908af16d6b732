"""Where a result came from: package version, git revision, code version, content hashes.

Every ``summary.json`` (``provenance``) and every sweep row carries these, so a result can be
traced to the code and the scenario that made it. Layer 1 (standard library only).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 1  # of summary.json's provenance block and of a sweep's rows; bump on a breaking change
CODE_VERSION_ENV = "CCS_MJ_CODE_VERSION"  # if set, the code version, verbatim


def package_version() -> str:
    """The installed ccs-mj version."""
    from ccs_mj import __version__
    return str(__version__)


@functools.cache
def git_revision() -> str | None:
    """The git commit of the checkout the package runs from, or None (not a checkout, no git)."""
    root = Path(__file__).resolve().parents[2]  # ccs_mj/core/ → the checkout
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"})
    except (OSError, subprocess.SubprocessError):
        return None
    rev = out.stdout.strip()
    return rev if out.returncode == 0 and rev else None


def code_version() -> str:
    """The version that results are made by: ``<version>+g<12 hex of the commit>`` (just
    ``<version>`` outside a git checkout), or ``$CCS_MJ_CODE_VERSION`` when set.

    Uncommitted edits are not part of it: a result records the code that was committed. The
    variable pins the version, e.g. for workers that run the same release from checkouts at
    different commits.
    """
    pinned = os.environ.get(CODE_VERSION_ENV)
    return pinned if pinned else _code_version()


@functools.cache
def _code_version() -> str:
    rev = git_revision()
    return package_version() + (f"+g{rev[:12]}" if rev else "")


def canonical_json(obj: Any) -> str:
    """Sorted keys, no spaces, ASCII, shortest float repr; NaN/inf refused (not JSON)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def digest(obj: Any, n: int = 16) -> str:
    """First ``n`` hex digits of the SHA-256 of ``obj``'s canonical JSON."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


def scenario_digest(name: str, raw: dict) -> str:
    """Content hash of a resolved scenario document and its name (not where the file was); the
    ``scenario_hash`` of sweep rows."""
    return digest({"name": name, "raw": raw})


def provenance(scenario_name: str, scenario_raw: dict, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``provenance`` block of a summary: schema and code versions, git revision, scenario hash,
    the options the run was started with (e.g. the CLI's)."""
    return {"schema_version": SCHEMA_VERSION, "ccs_mj_version": package_version(), "code_version": code_version(),
            "git_rev": git_revision(), "scenario_hash": scenario_digest(scenario_name, scenario_raw),
            "options": dict(options or {})}
