"""Hypothesis profiles: `make test` runs a bounded number of cases a handler, `make fuzz` (FGC_FUZZ=1) at
least 10 000 (FGC_FUZZ_CASES=N for a shorter or longer run). A deadline per case turns a hang (or a
quadratic blow-up) into a failure, not a stall."""

from __future__ import annotations

import os
from datetime import timedelta

from hypothesis import HealthCheck, settings

_common = dict(deadline=timedelta(seconds=5), suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("ci", max_examples=150, **_common)
settings.register_profile("fuzz", max_examples=int(os.environ.get("FGC_FUZZ_CASES", "10000")), **_common)
settings.load_profile("fuzz" if os.environ.get("FGC_FUZZ") else "ci")
