"""Latency figures as every summary reports them: a percentile of a list of
times in ms, rounded to 0.01 ms; None for no times."""
from __future__ import annotations

import numpy as np


def percentile_ms(times, q: float) -> float | None:
    a = np.asarray(times, dtype=float)
    return round(float(np.percentile(a, q)), 2) if a.size else None
