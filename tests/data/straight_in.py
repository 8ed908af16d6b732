"""A test controller plugin that ignores every plan and obstacle: the cannula straight in at the needle's
speed, the stylet retracted, until the target's depth (what a careless controller does)."""

from __future__ import annotations

import numpy as np

from ccs_mj.sim.cosim import Command, CommanderContext, Tick


class StraightIn:
    def __init__(self, ctx: CommanderContext) -> None:
        self.v, self.dt = ctx.v_d, ctx.dt
        self.s = 0.0

    def command(self, tick: Tick) -> Command:
        if tick.tip[0] >= tick.target[0]:
            return Command(np.array([self.s, 0.0, 0.0]), np.zeros(3), None, "target_depth")
        s0, self.s = self.s, self.s + self.v * self.dt
        return Command(np.array([s0, 0.0, 0.0]), np.array([self.v, 0.0, 0.0]), None)
