"""Names from data files made safe: as one path component (file systems) and as text (terminals).

A scenario's or a sweep's ``name`` is data: it may hold ``../``, path separators, NUL, escape codes
or hundreds of characters. :func:`safe_component` turns any name into one portable folder or file
name that stays where it is put; :func:`printable` turns any text into one that a terminal shows
as written (no escape sequence is interpreted, no line is forged).
"""

from __future__ import annotations

import hashlib
import re
import unicodedata

#: the longest component :func:`safe_component` returns (file systems allow 255 bytes; room is left
#: for the prefixes and suffixes the callers add, e.g. ``sweep-`` or ``-intraop-t1-s0-1a2b3c4d``)
MAX_COMPONENT = 80
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def short_hash(text: str, n: int = 8) -> str:
    """The first ``n`` hex digits of the sha256 of ``text`` (UTF-8; lone surrogates escaped)."""
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:n]


def safe_component(name: str, max_len: int = MAX_COMPONENT) -> str:
    """``name`` as one path component: ASCII letters, digits and ``. _ + -`` only, not starting with a
    dot or a dash, at most ``max_len`` characters.

    A name that is already such a component is returned unchanged (``paper`` stays ``paper``). Any
    other is transliterated (accents dropped), its other characters replaced by ``-``, cut to fit,
    and given ``-`` and :func:`short_hash` of the original, so two different names never share a
    component by being cleaned alike. ``..``, ``/``, NUL or an empty name become ``unnamed-HASH``.
    """
    name = str(name)
    if 0 < len(name) <= max_len and not _UNSAFE.search(name) and name[0] not in ".-":
        return name
    ascii_ = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode("ascii")
    core = _UNSAFE.sub("-", ascii_).strip(".-") or "unnamed"
    core = re.sub(r"-{2,}", "-", core)
    tag = short_hash(name)
    core = core[: max(1, max_len - len(tag) - 1)].rstrip(".-") or "unnamed"
    return f"{core}-{tag}"


def printable(text: object, keep_newlines: bool = False) -> str:
    """``text`` with every control or format character shown as an escape (``\\x1b``, ``\\x00``,
    ``\\u202e``), so that a terminal prints it as written: no escape sequence is interpreted. Newlines
    and tabs are escaped too unless ``keep_newlines`` (a message's own line breaks): what comes from
    data never starts a line of its own."""
    s = str(text)
    if s.isprintable():
        return s
    out = []
    for ch in s:
        if ch.isprintable() or (keep_newlines and ch == "\n"):
            out.append(ch)
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return "".join(out)
