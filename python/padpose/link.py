"""The autopilot link the flight loop talks to, and a simulated one.

:class:`AutopilotLink` is what :class:`padpose.loop.FlightLoop` uses of a link; :class:`padpose.mavlink.MavLink`
is the real one (pymavlink, a receive thread, TIMESYNC). :class:`SimLink` plays the autopilot in the same
process: the simulator (or a test) feeds it the vehicle's attitude, position and flight mode at given times
on the loop's own clock, and it keeps every message the loop sends. ``padpose demo`` flies the flight loop
against it, and the loop's unit tests run frame by frame against it with a fake clock: no sockets, no sleeps.
"""
from __future__ import annotations

import bisect
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class AttitudeSample:
    roll: float
    pitch: float
    yaw: float


def euler_rates(roll: float, pitch: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rates, rad/s, of a ZYX attitude turning at body rates (p, q, r) rad/s (MAVLink
    ATTITUDE's rollspeed, pitchspeed, yawspeed)."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(1e-6, math.cos(pitch))
    return (p + (q * sr + r * cr) * math.sin(pitch) / cp, q * cr - r * sr, (q * sr + r * cr) / cp)


def body_rates(roll: float, pitch: float, droll: float, dpitch: float, dyaw: float) -> tuple[float, float, float]:
    """The body rates (p, q, r) rad/s of a ZYX attitude whose angles change at (droll, dpitch, dyaw) rad/s:
    what ATTITUDE's rollspeed, pitchspeed, yawspeed carry (``euler_rates`` undoes it)."""
    sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
    return droll - dyaw * sp, dpitch * cr + dyaw * sr * cp, -dpitch * sr + dyaw * cr * cp


def hermite(v0, v1, m0, m1, s):
    """The cubic from v0 to v1 with end slopes m0, m1 (per unit of s) at s in [0, 1]: (value, slope per unit
    of s). Scalars or numpy arrays."""
    s2, s3 = s * s, s * s * s
    value = (2 * s3 - 3 * s2 + 1) * v0 + (s3 - 2 * s2 + s) * m0 + (3 * s2 - 2 * s3) * v1 + (s3 - s2) * m1
    slope = (6 * s2 - 6 * s) * v0 + (3 * s2 - 4 * s + 1) * m0 + (6 * s - 6 * s2) * v1 + (3 * s2 - 2 * s) * m1
    return value, slope


class History:
    """Time-ordered samples (t, vector); angle columns unwrapped.

    Between two samples a value is interpolated linearly, except for an angle column that has a rate column
    (``rate_cols``: angle column -> the column holding its rate, per second): where both samples carry a rate
    that agrees with the change between them, the angle follows the cubic with those end values and end rates
    (Hermite), which is what lets the attitude bridge an autopilot's stall while the vehicle turns. Linear
    interpolation across a gap of h seconds is off by up to A h^2 / 8 for an angular acceleration A (a
    multicopter's 5-10 rad/s^2 give 1-3 deg across 0.4 s), the cubic by a term in h^4; so a gap is bridged
    up to ``max_gap_s`` with agreeing rates and only up to ``max_linear_gap_s`` without them."""

    RATE_AGREE_FRAC = 0.3    # rates agree with the change d across a gap when |d - h (w0 + w1) / 2| <= this * |d| ...
    RATE_AGREE_ABS = 0.01    # ... or this many radians (a still vehicle's gyro noise across half a second)

    def __init__(self, maxlen: int = 1000, angle_cols: tuple[int, ...] = (), rate_cols: dict[int, int] | None = None,
                 max_linear_gap_s: float = 0.25):
        self.t: deque[float] = deque(maxlen=maxlen)
        self.v: deque[np.ndarray] = deque(maxlen=maxlen)
        self.angle_cols = angle_cols
        self.rate_cols = dict(rate_cols or {})
        self.max_linear_gap_s = float(max_linear_gap_s) if self.rate_cols else math.inf
        self.lock = threading.Lock()

    def clear(self) -> None:
        with self.lock:
            self.t.clear()
            self.v.clear()

    def _rates_fit(self, v0, v1, h: float, c: int, k: int) -> bool:
        """Whether both samples carry the rate (column k) of angle column c, and those rates agree with the
        angle's change over the h seconds between them (a sender that fills them with zeros does not)."""
        d, w0, w1 = v1[c] - v0[c], v0[k], v1[k]
        return (math.isfinite(w0) and math.isfinite(w1)
                and abs(d - 0.5 * h * (w0 + w1)) <= max(self.RATE_AGREE_FRAC * abs(d), self.RATE_AGREE_ABS))

    def add(self, t: float, v) -> None:
        v = np.asarray(v, dtype=float)
        with self.lock:
            if self.t and t <= self.t[-1]:
                if t == self.t[-1]:
                    self.v[-1] = v
                    return
                # out of order: insert in place (rare; small deque). A full deque drops its oldest first
                # (deque.insert raises on a full deque).
                if len(self.t) == self.t.maxlen:
                    self.t.popleft()
                    self.v.popleft()
                    if not self.t or t < self.t[0]:
                        return  # older than everything kept
                i = bisect.bisect(list(self.t), t)
                self.t.insert(i, t)
                self.v.insert(i, v)
                return
            self.t.append(t)
            self.v.append(v)

    def __len__(self) -> int:
        return len(self.t)

    def latest(self):
        with self.lock:
            return (self.t[-1], self.v[-1].copy()) if self.t else (None, None)

    def at(self, t: float, max_hold_s: float = 0.1, max_gap_s: float = 0.5):
        """Value at t: interpolated between the samples around t; the last sample when t is at most
        ``max_hold_s`` after it; None when t is outside the history or the bracketing gap is too long to
        bridge (``max_gap_s``; ``max_linear_gap_s`` where the rates are missing or disagree)."""
        with self.lock:
            if not self.t:
                return None
            ts = list(self.t)
            i = bisect.bisect_right(ts, t)
            if i == 0:
                return None
            if ts[i - 1] == t:
                return self.v[i - 1].copy()  # a sample at t itself, however far its neighbours are
            if i == len(ts):
                return self.v[-1].copy() if t - ts[-1] <= max_hold_s else None
            t0, t1 = ts[i - 1], ts[i]
            h = t1 - t0
            if h > max_gap_s:
                return None
            a = (t - t0) / h if h > 0 else 0.0
            v0, v1 = self.v[i - 1], self.v[i].copy()
        for c in self.angle_cols:
            d = v1[c] - v0[c]
            v1[c] = v0[c] + (d + math.pi) % (2 * math.pi) - math.pi
        out = (1 - a) * v0 + a * v1
        if self.rate_cols and h > 0:
            if all(self._rates_fit(v0, v1, h, c, k) for c, k in self.rate_cols.items()):
                for c, k in self.rate_cols.items():
                    out[c] = hermite(v0[c], v1[c], h * v0[k], h * v1[k], a)[0]
            elif h > self.max_linear_gap_s:
                return None
        for c in self.angle_cols:
            out[c] = (out[c] + math.pi) % (2 * math.pi) - math.pi
        return out


class LinkState:
    """What a link knows of the autopilot, on the loop's clock: histories of attitude (roll, pitch, yaw),
    local position (NED and velocity), global position (lat, lon, alt, relative alt) and rangefinder distance,
    and the flight modes announced; with the queries the flight loop makes. ``MavLink`` fills it from the
    wire, ``SimLink`` from the simulator."""

    # Whether the autopilot's clock is known to be the one the histories are on (``MavLink``: False after a
    # reconnection until a TIMESYNC round trip on it); the flight loop sends nothing while it is False.
    clock_confirmed: bool = True

    def __init__(self, maxlen: int = 1000):
        # roll pitch yaw (rad), their rates (rad/s, NaN where the sender gave none)
        self.attitude = History(maxlen, angle_cols=(0, 1, 2), rate_cols={0: 3, 1: 4, 2: 5})
        self.local_pos = History(maxlen)      # x y z vx vy vz (NED, m, m/s)
        self.global_pos = History(maxlen)     # lat lon (deg) alt relative_alt (m)
        self.distance = History(maxlen)       # metres
        self.gimbal = History(maxlen)         # the camera gimbal's attitude: w x y z, yaw-in-earth-frame flag (0/1)
        self._mode_changes: deque = deque(maxlen=64)  # (time of the announcement, new mode name)
        self._mode_lock = threading.Lock()
        # The newest attitude sample's time (this clock) as it arrived, before the link judged it (accepted,
        # waiting for a second to agree, or refused): with the newest accepted one, the flight log tells a stream
        # that had not arrived (the autopilot, the transport or this process late) from one the link held back.
        self.attitude_heard_t: float | None = None

    def _mode_changed(self, t: float, name: str) -> None:
        with self._mode_lock:
            self._mode_changes.append((t, name))

    def attitude_at(self, t: float, wait_s: float = 0.0, max_hold_s: float = 0.1) -> AttitudeSample | None:
        """Attitude interpolated at time t (``MavLink`` can also wait for a sample after t)."""
        v = self.attitude.at(t, max_hold_s=max_hold_s)
        return None if v is None else AttitudeSample(float(v[0]), float(v[1]), float(v[2]))

    def add_attitude(self, t: float, rpy, body_rates=None) -> None:
        """One attitude sample (roll, pitch, yaw rad), with the body rates (p, q, r) rad/s where known."""
        roll, pitch, yaw = (float(x) for x in rpy)
        rates = (math.nan,) * 3
        if body_rates is not None and all(math.isfinite(float(x)) for x in body_rates):
            rates = euler_rates(roll, pitch, *(float(x) for x in body_rates))
        if self.attitude_heard_t is None or t > self.attitude_heard_t:
            self.attitude_heard_t = float(t)
        self.attitude.add(float(t), (roll, pitch, yaw, *rates))

    def add_gimbal(self, t: float, q, yaw_in_earth: bool = False) -> None:
        """One gimbal attitude sample (quaternion w, x, y, z; see ``padpose.gimbal``), kept on the same
        hemisphere as the one before so that interpolation takes the short way."""
        q = np.asarray(q, float).reshape(4)
        q = q / np.linalg.norm(q)
        _, last = self.gimbal.latest()
        if last is not None and float(np.dot(last[:4], q)) < 0:
            q = -q
        self.gimbal.add(float(t), (*q, 1.0 if yaw_in_earth else 0.0))

    def gimbal_at(self, t: float, max_hold_s: float = 0.1):
        """(quaternion w x y z, yaw_in_earth) of the gimbal at time t, interpolated and normalised; None
        outside the samples, or where the samples around t are more than 0.5 s apart."""
        v = self.gimbal.at(t, max_hold_s=max_hold_s)
        if v is None:
            return None
        q = v[:4] / np.linalg.norm(v[:4])
        return q, bool(v[4] > 0.5)

    def gimbal_rate_at(self, t: float, span_s: float = 0.04) -> float | None:
        """How fast the gimbal turns around time t, deg/s: the rotation between its attitudes ``span_s``
        apart, centred on t where samples allow (None without two)."""
        a = self.gimbal_at(t - span_s / 2, max_hold_s=0.0) or self.gimbal_at(t - span_s, max_hold_s=0.0)
        b = self.gimbal_at(t + span_s / 2, max_hold_s=0.0) or self.gimbal_at(t, max_hold_s=0.1)
        if a is None or b is None:
            return None
        d = abs(float(np.dot(a[0], b[0])))
        return math.degrees(2.0 * math.acos(min(1.0, d))) / span_s

    def mode_at(self, t: float) -> str:
        """The flight mode the autopilot had announced at time t ("" before its first announcement)."""
        with self._mode_lock:
            name = ""
            for t_change, m in self._mode_changes:
                if t_change > t:
                    break
                name = m
            return name

    def local_position_at(self, t: float, max_hold_s: float = 0.3) -> np.ndarray | None:
        v = self.local_pos.at(t, max_hold_s=max_hold_s)
        return None if v is None else v[0:3]

    def global_position_at(self, t: float, max_hold_s: float = 1.0):
        return self.global_pos.at(t, max_hold_s=max_hold_s)


class AutopilotLink(Protocol):
    """What the flight loop needs of a link (``MavLink`` and ``SimLink`` both have it)."""

    connected: bool
    mode: str
    attitude: History        # (t, [roll, pitch, yaw]) samples on the loop's clock
    attitude_heard_t: float | None  # the newest attitude sample's time as it arrived, before it was judged
    clock_confirmed: bool    # False while a target would be stamped on a clock not yet confirmed
    global_pos: History      # (t, [lat, lon, alt, relative_alt])

    @property
    def offset_s(self) -> float | None: ...  # autopilot clock - loop clock, s
    def attitude_at(self, t: float, wait_s: float = 0.0, max_hold_s: float = 0.1) -> AttitudeSample | None: ...
    def mode_at(self, t: float) -> str: ...
    def local_position_at(self, t: float, max_hold_s: float = 0.3) -> np.ndarray | None: ...
    def global_position_at(self, t: float, max_hold_s: float = 1.0): ...
    def to_autopilot_us(self, t_local: float) -> int | None: ...
    def to_autopilot(self, t_local: float) -> tuple[int | None, float | None]: ...  # (us, the most it is off, s)
    def send_landing_target(self, fields: dict) -> bool: ...
    def send_target_relative(self, fields: dict) -> bool: ...
    def gimbal_at(self, t: float, max_hold_s: float = 0.1): ...
    def send_gimbal_pitchyaw(self, pitch_deg: float, yaw_deg: float) -> bool: ...


class SimLink(LinkState):
    """An autopilot in the loop's own process (see the module docstring). Its clock is the loop's, offset
    by ``boot_offset_s`` (so LANDING_TARGET's ``time_usec`` is checked against a clock of its own)."""

    def __init__(self, boot_offset_s: float = 5.0, mode: str = "LAND"):
        super().__init__(5000)
        self.connected = True
        self.mode = mode
        self._mode_changed(-math.inf, mode)
        self.boot_offset_s = float(boot_offset_s)
        self.sent: list[dict] = []
        self.sent_relative: list[dict] = []
        self.gimbal_commands: list[tuple[float, float]] = []  # (pitch, yaw) deg, as MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
        self.counts = {"sent_targets": 0, "sent_target_relative": 0, "gimbal_commands": 0}

    # ------------------------------------------------------------------ what the simulator feeds
    def feed_attitude(self, t: float, roll: float, pitch: float, yaw: float, rates=None) -> None:
        """One attitude sample; ``rates``: body rates (p, q, r) rad/s, as ATTITUDE carries them, if known."""
        self.add_attitude(float(t), (roll, pitch, yaw), rates)

    def feed_local_position(self, t: float, ned, vel=(0.0, 0.0, 0.0)) -> None:
        self.local_pos.add(float(t), tuple(ned) + tuple(vel))

    def feed_global_position(self, t: float, lat: float, lon: float, alt: float = 0.0, rel_alt: float = 0.0) -> None:
        self.global_pos.add(float(t), (lat, lon, alt, rel_alt))

    def feed_gimbal(self, t: float, q, yaw_in_earth: bool = False) -> None:
        self.add_gimbal(t, q, yaw_in_earth)

    def set_mode(self, t: float, mode: str) -> None:
        self._mode_changed(float(t), mode)
        self.mode = mode

    # ------------------------------------------------------------------ what the loop asks
    @property
    def offset_s(self) -> float | None:
        return self.boot_offset_s

    def to_autopilot_us(self, t_local: float) -> int | None:
        return max(0, int(round((t_local + self.boot_offset_s) * 1e6)))

    def to_autopilot(self, t_local: float) -> tuple[int | None, float | None]:
        return self.to_autopilot_us(t_local), 0.0  # the simulated clock is known exactly

    def _keep(self, sent: list, count: str, message) -> bool:
        """What the autopilot would receive: kept in ``sent`` and counted, while the link is up."""
        if not self.connected:
            return False
        sent.append(message)
        self.counts[count] += 1
        return True

    def send_landing_target(self, fields: dict) -> bool:
        return self._keep(self.sent, "sent_targets", dict(fields))

    def send_target_relative(self, fields: dict) -> bool:
        return self._keep(self.sent_relative, "sent_target_relative", dict(fields))

    def send_gimbal_pitchyaw(self, pitch_deg: float, yaw_deg: float) -> bool:
        return self._keep(self.gimbal_commands, "gimbal_commands", (float(pitch_deg), float(yaw_deg)))

    def close(self) -> None:
        self.connected = False


__all__ = ["AttitudeSample", "History", "euler_rates", "body_rates", "hermite", "LinkState", "AutopilotLink", "SimLink"]
