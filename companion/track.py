"""An aircraft's recent track at 1 Hz, as the social model reads it: one home
for the ownship (10-Hz telemetry), ADS-B traffic (reports every 1-5 s) and
the simulator's aircraft (samples on the whole seconds)."""
from __future__ import annotations

from collections import deque

import numpy as np

HISTORY_PERIOD_S = 1.0      # the social model reads tracks at 1 Hz ...
HISTORY_SPAN_S = 20.0       # ... over the last 20 s


class TrackHistory:
    """Where an aircraft has been: samples as they come (any times, oldest
    first), and the same track at the 1-Hz instants ending now.

    Samples added on the whole seconds (a simulation's clock) come back
    exactly; irregular ones (10-Hz telemetry, ADS-B refreshed every 1-5 s)
    are interpolated, and the newest instants before `now` extrapolated
    along the last sample's velocity."""

    def __init__(self, period_s: float = HISTORY_PERIOD_S, span_s: float = HISTORY_SPAN_S):
        self.period = period_s
        self.span = span_s
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()
        self._keep = int(round(span_s / period_s)) + 1     # samples on the whole periods

    def add(self, t: float, position) -> None:
        p = np.asarray(position, dtype=float)
        if self._t and t <= self._t[-1]:
            if t == self._t[-1]:          # a repeat of the same instant: the newer wins
                self._p[-1] = p
            return                         # out of order: older than what we have
        self._t.append(float(t))
        self._p.append(p)
        # keep the span (plus one sample before it, to interpolate from)
        while len(self._t) > self._keep and self._t[1] <= t - self.span:
            self._t.popleft()
            self._p.popleft()

    def __len__(self) -> int:
        return len(self._t)

    @property
    def last_time(self) -> float | None:
        return self._t[-1] if self._t else None

    def samples(self) -> np.ndarray:
        """(k, 3) the samples kept, oldest first."""
        return np.array(self._p) if self._p else np.zeros((0, 3))

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """(times (k,), positions (k, 3)) of the samples of the last `seconds`."""
        if not self._t:
            return np.zeros(0), np.zeros((0, 3))
        t = np.array(self._t)
        keep = t >= t[-1] - seconds
        return t[keep], np.array(self._p)[keep]

    def resampled(self, now: float, position_now) -> np.ndarray:
        """(k, 3) positions at now - span, ..., now - 1 s, now (only the
        instants the samples cover, or after them), ending at `position_now`.
        Instants after the last sample lie on the line from it to
        `position_now`."""
        pos_now = np.asarray(position_now, dtype=float)
        if not self._t:
            return pos_now[None, :]
        ts = np.array(self._t)
        ps = np.array(self._p)
        n = int(round(self.span / self.period))
        times = now - self.period * np.arange(n, 0, -1)
        times = times[times >= ts[0] - 1e-9]
        # the samples, then `now` itself: between the last sample and now the
        # track is the straight line to where the aircraft is now
        if now > ts[-1] + 1e-9:
            ts = np.append(ts, now)
            ps = np.vstack([ps, pos_now])
        out = np.empty((len(times) + 1, 3))
        for k in range(3):
            out[:-1, k] = np.interp(times, ts, ps[:, k])
        out[-1] = pos_now
        return out
