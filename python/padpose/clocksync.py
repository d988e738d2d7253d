"""The autopilot's clock against this computer's, from MAVLink TIMESYNC round trips.

Each round trip gives an offset (autopilot time - local time, measured at the midpoint of the trip) and
the trip's duration. NTP's rule: the shortest trips have the least asymmetric delay, so only trips within
0.5 ms (or a quarter) of the shortest recent one are used. Over the last ``WINDOW_S`` seconds those give a
line, offset(t) = a + b (t - t_ref): ``b`` is the drift of the two clocks (tens of ppm for two crystals,
per cent for a simulator that cannot keep real time under load), so a mapping made a second after the
last trip is still right. A trip whose offset is more than ``JUMP_S`` from the line means the autopilot's
clock jumped (it restarted): the history starts again.
"""
from __future__ import annotations

from collections import deque

WINDOW_S = 8.0   # round trips older than this are forgotten, s
JUMP_S = 0.5     # an offset this far from the line is a clock jump (an autopilot restart), s
MAX_DRIFT = 0.2  # a fitted drift beyond +-20 % is not believed (the offset is then held constant)


class ClockSync:
    def __init__(self):
        self.samples: deque = deque(maxlen=64)  # (local time at the trip's midpoint, rtt, offset)
        self._a: float | None = None
        self._b = 0.0
        self._t_ref = 0.0

    def clear(self) -> None:
        self.samples.clear()
        self._a = None
        self._b = 0.0

    @property
    def synced(self) -> bool:
        return self._a is not None

    @property
    def drift(self) -> float:
        """The fitted rate of the autopilot's clock against ours, minus 1 (0: none)."""
        return self._b

    def offset_at(self, t: float) -> float | None:
        """Autopilot time - local time at local time t (None before the first round trip)."""
        if self._a is None:
            return None
        return self._a + self._b * (t - self._t_ref)

    def add(self, t_mid: float, rtt: float, offset: float) -> bool:
        """One round trip; returns True when it shows a clock jump (the history was cleared first)."""
        jumped = False
        pred = self.offset_at(t_mid)
        if pred is not None and abs(offset - pred) > JUMP_S:
            self.clear()
            jumped = True
        self.samples.append((t_mid, rtt, offset))
        while self.samples and self.samples[0][0] < t_mid - WINDOW_S:
            self.samples.popleft()
        self._fit(t_mid)
        return jumped

    def _fit(self, t_now: float) -> None:
        rtt_min = min(s[1] for s in self.samples)
        good = [s for s in self.samples if s[1] <= rtt_min + max(0.0005, 0.25 * rtt_min)]
        best = min(self.samples, key=lambda s: s[1])
        self._t_ref = t_now
        if len(good) >= 3 and good[-1][0] - good[0][0] >= 1.5:
            n = len(good)
            mt = sum(s[0] for s in good) / n
            mo = sum(s[2] for s in good) / n
            stt = sum((s[0] - mt) ** 2 for s in good)
            b = sum((s[0] - mt) * (s[2] - mo) for s in good) / stt if stt > 0 else 0.0
            if abs(b) <= MAX_DRIFT:
                self._b = b
                self._a = mo + b * (t_now - mt)
                return
        self._b = 0.0
        self._a = best[2]


__all__ = ["ClockSync", "WINDOW_S", "JUMP_S"]
