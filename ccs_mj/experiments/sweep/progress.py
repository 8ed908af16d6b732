"""Progress of a sweep: a tqdm bar (rate, ETA) on a terminal, plain periodic lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import IO, Any


def _duration(s: float) -> str:
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{s // 60:.0f} min {s % 60:02.0f} s"
    return f"{s // 3600:.0f} h {(s % 3600) // 60:02.0f} min"


class Progress:
    """Counts finished jobs of this session; ``done_before`` are the rows a rerun skips.

    ``mode``: "bar" (tqdm), "lines" (a line every ``every_s`` seconds and at the end), "off",
    or None to choose: a bar when ``stream`` is a terminal and tqdm is installed, else lines.
    """

    def __init__(self, name: str, total: int, done_before: int = 0, *, mode: str | None = None,
                 stream: IO[str] | None = None, every_s: float = 10.0) -> None:
        self.name = name
        self.total = total
        self.done_before = done_before
        self.done = 0
        self.errors = 0
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.t0 = time.perf_counter()
        self._last_line = self.t0
        self._bar: Any = None
        if mode is None:
            mode = "bar" if _isatty(self.stream) and _has_tqdm() else "lines"
        self.mode = mode
        if mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=done_before, unit="run", desc=name, file=self.stream,
                             dynamic_ncols=True, smoothing=0.1)

    def rate(self) -> float:
        """Jobs per second finished in this session."""
        dt = time.perf_counter() - self.t0
        return self.done / dt if dt > 0 else 0.0

    def line(self) -> str:
        finished = self.done_before + self.done
        r = self.rate()
        left = self.total - finished
        eta = f", ETA {_duration(left / r)}" if r > 0 and left > 0 else ""
        skipped = f", {self.done_before} kept from before" if self.done_before else ""
        if not self.done:
            return f"sweep {self.name}: {finished}/{self.total} runs{skipped}" + (", nothing to run" if not left
                                                                                 else ", none finished yet")
        return (f"sweep {self.name}: {finished}/{self.total} runs{skipped}, {self.errors} error(s), "
                f"{r:.2f} runs/s{eta}, {_duration(time.perf_counter() - self.t0)} elapsed")

    def update(self, ok: bool) -> None:
        self.done += 1
        self.errors += 0 if ok else 1
        if self._bar is not None:
            self._bar.update(1)
            if self.errors:
                self._bar.set_postfix(errors=self.errors, refresh=False)
        elif self.mode == "lines" and time.perf_counter() - self._last_line >= self.every_s:
            self.print(self.line())

    def tick(self) -> None:
        """Called while waiting: a plain line when one is due even though nothing finished."""
        if self.mode == "lines" and time.perf_counter() - self._last_line >= self.every_s:
            self.print(self.line())

    def print(self, text: str) -> None:
        self._last_line = time.perf_counter()
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        elif self.mode != "off":
            print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self.mode != "off":
            print(self.line(), file=self.stream, flush=True)


def _isatty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _has_tqdm() -> bool:
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True
