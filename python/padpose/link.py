"""The autopilot link the flight loop talks to, and a simulated one.

:class:`AutopilotLink` is what :class:`padpose.loop.FlightLoop` uses of a link; :class:`padpose.mavlink.MavLink`
is the real one (pymavlink, a receive thread, TIMESYNC). :class:`SimLink` plays the autopilot in the same
process: the simulator (or a test) feeds it the vehicle's attitude, position and flight mode at given times
on the loop's own clock, and it keeps every message the loop sends. ``padpose demo`` flies the flight loop
against it, and the loop's unit tests run frame by frame against it with a fake clock: no sockets, no sleeps.
"""
from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .mavlink import AttitudeSample, History


class AutopilotLink(Protocol):
    """What the flight loop needs of a link (``MavLink`` and ``SimLink`` both have it)."""

    connected: bool
    mode: str
    attitude: History        # (t, [roll, pitch, yaw]) samples on the loop's clock
    global_pos: History      # (t, [lat, lon, alt, relative_alt])

    @property
    def offset_s(self) -> float | None: ...  # autopilot clock - loop clock, s
    def attitude_at(self, t: float, wait_s: float = 0.0, max_hold_s: float = 0.1) -> AttitudeSample | None: ...
    def mode_at(self, t: float) -> str: ...
    def local_position_at(self, t: float, max_hold_s: float = 0.3) -> np.ndarray | None: ...
    def global_position_at(self, t: float, max_hold_s: float = 1.0): ...
    def to_autopilot_us(self, t_local: float) -> int | None: ...
    def send_landing_target(self, fields: dict) -> bool: ...
    def send_target_relative(self, fields: dict) -> bool: ...


class SimLink:
    """An autopilot in the loop's own process (see the module docstring). Its clock is the loop's, offset
    by ``boot_offset_s`` (so LANDING_TARGET's ``time_usec`` is checked against a clock of its own)."""

    def __init__(self, boot_offset_s: float = 5.0, mode: str = "LAND"):
        self.connected = True
        self.mode = mode
        self._modes: list[tuple[float, str]] = [(-math.inf, mode)]
        self.attitude = History(5000, angle_cols=(0, 1, 2))
        self.local_pos = History(5000)
        self.global_pos = History(5000)
        self.boot_offset_s = float(boot_offset_s)
        self.sent: list[dict] = []
        self.sent_relative: list[dict] = []
        self.counts = {"sent_targets": 0, "sent_target_relative": 0}

    # ------------------------------------------------------------------ what the simulator feeds
    def feed_attitude(self, t: float, roll: float, pitch: float, yaw: float) -> None:
        self.attitude.add(float(t), (roll, pitch, yaw))

    def feed_local_position(self, t: float, ned, vel=(0.0, 0.0, 0.0)) -> None:
        self.local_pos.add(float(t), tuple(ned) + tuple(vel))

    def feed_global_position(self, t: float, lat: float, lon: float, alt: float = 0.0, rel_alt: float = 0.0) -> None:
        self.global_pos.add(float(t), (lat, lon, alt, rel_alt))

    def set_mode(self, t: float, mode: str) -> None:
        self._modes.append((float(t), mode))
        self.mode = mode

    # ------------------------------------------------------------------ what the loop asks
    @property
    def offset_s(self) -> float | None:
        return self.boot_offset_s

    def attitude_at(self, t: float, wait_s: float = 0.0, max_hold_s: float = 0.1) -> AttitudeSample | None:
        v = self.attitude.at(t, max_hold_s=max_hold_s)
        return None if v is None else AttitudeSample(float(v[0]), float(v[1]), float(v[2]))

    def mode_at(self, t: float) -> str:
        name = ""
        for t_change, m in self._modes:
            if t_change > t:
                break
            name = m
        return name

    def local_position_at(self, t: float, max_hold_s: float = 0.3) -> np.ndarray | None:
        v = self.local_pos.at(t, max_hold_s=max_hold_s)
        return None if v is None else v[0:3]

    def global_position_at(self, t: float, max_hold_s: float = 1.0):
        return self.global_pos.at(t, max_hold_s=max_hold_s)

    def to_autopilot_us(self, t_local: float) -> int | None:
        return max(0, int(round((t_local + self.boot_offset_s) * 1e6)))

    def send_landing_target(self, fields: dict) -> bool:
        if not self.connected:
            return False
        self.sent.append(dict(fields))
        self.counts["sent_targets"] += 1
        return True

    def send_target_relative(self, fields: dict) -> bool:
        if not self.connected:
            return False
        self.sent_relative.append(dict(fields))
        self.counts["sent_target_relative"] += 1
        return True

    def close(self) -> None:
        self.connected = False


__all__ = ["AutopilotLink", "SimLink"]
