"""The README is a user's guide and the repository speaks of the project only.

* README.md stays a guide: at most ``README_MAX_LINES`` lines (results grow in docs/results.md);
* every relative link of README.md and docs/*.md points at a file that exists;
* no file narrates how the project was developed ("session 3", "issue 16", "before the issue"):
  a target is named by what it measures, history goes in CHANGELOG.md by version.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 250
NARRATION = re.compile(r"\bsessions? \d|\bin session\b|\bissue[- ]?#?\d|\bbefore the issue\b|\bissue-\d", re.I)
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".xml", ".cff", ".cfg", ""}


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        files = [ROOT / f for f in out.splitlines()]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an sdist): read the tree
        files = [p for p in ROOT.rglob("*") if ".venv" not in p.parts and ".git" not in p.parts]
    return [p for p in files if p.is_file() and p.suffix in TEXT_SUFFIXES and p.name != "CHANGELOG.md"]


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES}): move results to docs/"


@pytest.mark.parametrize("doc", ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))])
def test_relative_links_resolve(doc):
    path = ROOT / doc
    for target in LINK.findall(path.read_text(encoding="utf-8")):
        if "://" in target or target.startswith("mailto:"):
            continue
        assert (path.parent / target).exists(), f"{doc} links to {target}, which does not exist"


def test_nothing_narrates_the_development():
    me = Path(__file__).resolve()
    hits = []
    for p in _tracked():
        if p.resolve() == me:
            continue
        try:
            text = p.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for i, line in enumerate(text.splitlines(), 1):
            if NARRATION.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not hits, "the repository narrates its development (name targets by what they measure):\n" + "\n".join(hits)


def test_the_narration_pattern_catches_what_it_should():
    for bad in ("session 5 compiled", "the issue-16 target", "before the issue", "issue #12", "Issue 13's"):
        assert NARRATION.search(bad), bad
    for ok in ("tissue 12 mm", "a sweep session", "sessions[-1]", "the tissue issue"):
        assert not NARRATION.search(ok), ok
