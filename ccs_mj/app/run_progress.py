"""The progress of one ``ccs-mj run`` on a terminal: inserted depth against the depth to reach (tqdm).

Shown only when stderr is a terminal (nothing in logs and pipes, where the run's result lines say it
all) and not with ``--quiet``. It reads each control tick and changes nothing in the run.
"""

from __future__ import annotations

import sys
from typing import Any


class InsertionProgress:
    """``on_tick(tick, command)``: a bar of the inserted length [mm] (``tick.joints[0]``) out of
    ``total_mm``, with the simulated time [s]; ``enabled=None`` means "when stderr is a terminal"."""

    def __init__(self, total_mm: float, label: str = "run", enabled: bool | None = None) -> None:
        self.total = max(float(total_mm), 1e-9)
        self.enabled = sys.stderr.isatty() if enabled is None else bool(enabled)
        self._bar: Any = None
        self._shown = -1.0
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=round(self.total, 1), unit="mm", desc=label, file=sys.stderr, leave=False,
                             dynamic_ncols=True, mininterval=0.25,
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} mm "
                                        "[{elapsed}<{remaining}{postfix}]")

    def on_tick(self, tick: Any, command: Any = None) -> None:
        if self._bar is None:
            return
        done = round(min(max(float(tick.joints[0]), 0.0), self.total), 1)
        if done >= self._shown + 0.1:
            self._bar.update(done - self._bar.n)
            self._bar.set_postfix_str(f"t = {tick.t:.1f} s", refresh=False)
            self._shown = done

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
