"""When the flight loop looks for the pad: always, near the landing point (GPS), or while the autopilot
lands (LAND/RTL). The paper starts detection near the landing point."""
from __future__ import annotations

import math


def haversine_m(lat1, lon1, lat2, lon2) -> float:
    r = 6371008.8
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(math.sqrt(min(1.0, a)))


class Activation:
    """When the loop looks for the pad (paper: detection starts near the landing point).

    ``always``; ``gps``: once GLOBAL_POSITION_INT puts the vehicle within ``within_m`` of ``land_at``
    (latched: it stays on); ``autopilot_mode``: while the HEARTBEAT's flight mode is one of ``modes``
    (LAND, RTL); ``gps_or_mode``: either. ``reason`` says why the last frame was (not) used.
    """

    def __init__(self, cfg: dict):
        self.mode = cfg["activation.mode"]
        self.land_at = cfg["activation.land_at"]
        self.within_m = cfg["activation.within_m"]
        self.modes = set(cfg["activation.modes"])
        self.gps_latched = False
        self.reason = ""

    def _gps(self, link, t: float) -> bool:
        if self.gps_latched:
            self.reason = f"within {self.within_m:g} m of the landing point"
            return True
        g = link.global_position_at(t)
        if g is None:
            g = link.global_pos.latest()[1]
        if g is None:
            self.reason = "no GPS position (GLOBAL_POSITION_INT) yet"
            return False
        d = haversine_m(g[0], g[1], self.land_at[0], self.land_at[1])
        if d <= self.within_m:
            self.gps_latched = True
            self.reason = f"{d:.2f} m from the landing point, within {self.within_m:g} m"
            return True
        self.reason = f"{d:.2f} m from the landing point, starts within {self.within_m:g} m"
        return False

    def _flight_mode(self, link, t: float) -> bool:
        # The mode announced before the frame's capture (a frame taken before the switch to LAND is not used).
        mode = link.mode_at(t) if hasattr(link, "mode_at") else link.mode
        if not mode:
            self.reason = "no flight mode from the autopilot's HEARTBEAT yet"
            return False
        ok = mode.upper() in self.modes
        self.reason = f"mode {mode}" + ("" if ok else f", starts in {' or '.join(sorted(self.modes))}")
        return ok

    def active(self, link, t: float) -> bool:
        if self.mode == "always":
            self.reason = "always"
            return True
        if link is None:
            self.reason = "no MAVLink link to activate from"
            return False
        ok = False
        why = []
        if self.mode in ("gps", "gps_or_mode"):
            ok = self._gps(link, t)
            why.append(self.reason)
        if not ok and self.mode in ("autopilot_mode", "gps_or_mode"):
            ok = self._flight_mode(link, t)
            why.append(self.reason)
        self.reason = "; ".join(why)
        return ok


__all__ = ["Activation", "haversine_m"]
