"""This process's share of the machine when pytest-xdist runs the suite in several workers.

Every worker is a process of its own, so what is per process (tmp_path, the credentials directory, a
broker's free port taken from the kernel) is already its own. What is not is the fake cameras'
network: GVCP's port is fixed, so two cameras on one address collide. Each worker therefore takes its
own net, 127.0.<FGC_TEST_NET + worker number>.x; FGC_TEST_NET is the base a checkout was given.
"""

from __future__ import annotations

import os

MAX_NET = 254


def worker_index() -> int:
    """0 for a run without xdist (or its controller), n for xdist's worker gw<n>."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(name.removeprefix("gw")) if name.startswith("gw") else 0


def worker_count() -> int:
    return int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)


def base_net() -> int:
    value = int(os.environ.get("FGC_TEST_NET_BASE") or os.environ.get("FGC_TEST_NET") or 0)
    if not 0 <= value <= MAX_NET:
        raise ValueError(f"FGC_TEST_NET must be 0..{MAX_NET}, got {value}")
    return value


def claim_net() -> int:
    """Set FGC_TEST_NET of this worker (and of every process it starts) to base + worker number; return it.
    The base is kept in FGC_TEST_NET_BASE, so that calling this twice does not add the number twice."""
    base = base_net()
    os.environ.setdefault("FGC_TEST_NET_BASE", str(base))
    net = base + worker_index()
    if base + worker_count() - 1 > MAX_NET:
        raise ValueError(f"FGC_TEST_NET={base} leaves no room for {worker_count()} workers (net <= {MAX_NET})")
    os.environ["FGC_TEST_NET"] = str(net)
    return net
