"""What listens on the network (docs/security.md): ``--dask local`` binds its scheduler, workers and
dashboard to 127.0.0.1 only."""

from __future__ import annotations

import pytest


def _listening(pids: set[int]) -> set[str]:
    import psutil

    out = set()
    for pid in pids:
        for c in psutil.Process(pid).net_connections(kind="inet"):
            if c.status == psutil.CONN_LISTEN:
                out.add(c.laddr.ip)
    return out


def test_a_local_dask_cluster_listens_on_localhost_only():
    pytest.importorskip("distributed")
    import psutil

    from ccs_mj.experiments.sweep.executors import dask

    ex = dask("local", 1)
    try:
        pids = {psutil.Process().pid, *(p.pid for p in psutil.Process().children(recursive=True))}
        ips = _listening(pids)
        assert ips and ips <= {"127.0.0.1"}, ips  # scheduler, worker, nanny and the dashboard
    finally:
        ex.close()
