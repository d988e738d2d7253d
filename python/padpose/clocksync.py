"""The autopilot's clock against this computer's, from MAVLink TIMESYNC round trips.

Each round trip gives an offset (autopilot time - local time, measured at the midpoint of the trip) and
the trip's duration. NTP's rule: the shortest trips have the least asymmetric delay, so only trips within
0.5 ms (or a quarter) of the shortest recent one are used. Over the last ``WINDOW_S`` seconds those give a
line, offset(t) = a + b (t - t_ref): ``b`` is the drift of the two clocks (tens of ppm for two crystals,
per cent for a simulator that cannot keep real time under load), so a mapping made a second after the
last trip is still right. A trip whose offset is more than ``JUMP_S`` from the line means the autopilot's
clock jumped (it restarted): the history starts again.

Each trip also bounds the offset: the autopilot read its clock between our send and our receive, so the
true offset lies within half the trip's duration of the trip's offset. :meth:`ClockSync.bound_at` carries
that to the estimate: the best trip's half duration, or for the line, the sum of each trip's half duration
weighted by its least-squares weight at t (a line through points each within their half trip of the true
line is off by at most that, whatever the drift). The reader (the flight loop's thread) gets the offset and
its bound from one fit, never a half-updated one: each fit is a new immutable snapshot.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

WINDOW_S = 8.0   # round trips older than this are forgotten, s
JUMP_S = 0.5     # an offset this far from the line is a clock jump (an autopilot restart), s
MAX_DRIFT = 0.2  # a fitted drift beyond +-20 % is not believed (the offset is then held constant)


@dataclass(frozen=True)
class _Fit:
    """One estimate: offset(t) = a + b (t - t_ref); for the bound, the trips it rests on (their midpoint
    times and half durations) and, for a line, their mean time and spread (``stt`` 0: the best trip alone)."""

    a: float
    b: float
    t_ref: float
    times: tuple
    half_rtts: tuple
    mt: float = 0.0
    stt: float = 0.0

    def offset(self, t: float) -> float:
        return self.a + self.b * (t - self.t_ref)

    def bound(self, t: float) -> float:
        if self.stt <= 0.0:
            return self.half_rtts[0]
        n = len(self.times)
        return sum(abs(1.0 / n + (ti - self.mt) * (t - self.mt) / self.stt) * h
                   for ti, h in zip(self.times, self.half_rtts))


class ClockSync:
    def __init__(self):
        self.samples: deque = deque(maxlen=64)  # (local time at the trip's midpoint, rtt, offset)
        self._fit_now: _Fit | None = None

    def clear(self) -> None:
        self.samples.clear()
        self._fit_now = None

    @property
    def synced(self) -> bool:
        return self._fit_now is not None

    @property
    def drift(self) -> float:
        """The fitted rate of the autopilot's clock against ours, minus 1 (0: none)."""
        f = self._fit_now
        return 0.0 if f is None else f.b

    def offset_at(self, t: float) -> float | None:
        """Autopilot time - local time at local time t (None before the first round trip)."""
        f = self._fit_now
        return None if f is None else f.offset(t)

    def bound_at(self, t: float) -> float | None:
        """The most :meth:`offset_at` (t) can be off, s, from the round trips' durations (None before the
        first). For a clock that drifts while the best trip alone is used, add the drift over the time since
        that trip (tens of microseconds for a crystal)."""
        f = self._fit_now
        return None if f is None else f.bound(t)

    def map(self, t: float) -> tuple[float, float] | tuple[None, None]:
        """(offset, bound) at local time t from one fit; (None, None) before the first round trip."""
        f = self._fit_now
        return (None, None) if f is None else (f.offset(t), f.bound(t))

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
        if len(good) >= 3 and good[-1][0] - good[0][0] >= 1.5:
            n = len(good)
            mt = sum(s[0] for s in good) / n
            mo = sum(s[2] for s in good) / n
            stt = sum((s[0] - mt) ** 2 for s in good)
            b = sum((s[0] - mt) * (s[2] - mo) for s in good) / stt if stt > 0 else 0.0
            if abs(b) <= MAX_DRIFT and stt > 0:
                self._fit_now = _Fit(mo + b * (t_now - mt), b, t_now, tuple(s[0] for s in good),
                                     tuple(0.5 * s[1] for s in good), mt, stt)
                return
        self._fit_now = _Fit(best[2], 0.0, t_now, (best[0],), (0.5 * best[1],))


__all__ = ["ClockSync", "WINDOW_S", "JUMP_S"]
