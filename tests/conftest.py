"""Session set-up: compile (or load) the numba kernels once, before any test, as ``ccs-mj warmup`` does,
so that no test's timing or output depends on whether it happens to be the first to call a kernel."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled() -> None:
    from ccs_mj.tools.warmup import warm_up

    warm_up()
