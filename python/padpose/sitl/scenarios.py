"""The closed-loop scenarios and baselines of ``padpose sitl``.

Each landing (seeded): the pad lies 12 m from SITL's home at a random bearing and yaw; the vehicle takes
off, flies to a point ``start_offset_m`` from where GPS says the pad is, and switches to LAND with precision
landing on. What differs:

* ``calm``: the full pad (1.42 x 1.12 m), LAND from 20 m, no wind, no GPS error.
* ``gps-offset``: the same with the GPS off by 2-3 m (SITL's ``SIM_GPS1_GLTCH_*``, from boot), so GPS
  alone lands metres away.
* ``wind``: 5 m/s of wind with turbulence (``SIM_WIND_*``).
* ``high``: LAND from 30 m.
* ``quarter-pad``: the paper's 0.355 x 0.28 m pad, LAND from 10 m.
* ``short``: the full pad, LAND from 10 m (the CI test's landing).
* ``offset``: the same, the pad file naming a touchdown point 0.45 m right of and 0.35 m below its centre.
* ``gimbal``: LAND from 12 m, 16 m to the side of the pad (53 deg off straight down, outside the fixed camera's
  view), GPS off by 1-2 m, the camera on a simulated MAVLink gimbal (``padpose.sitl.gimbal``) that ArduPilot
  manages (``MNT1_TYPE 6``, on SERIAL2) and padpose points: at the GPS landing point first, then at the pad.
* ``far-start``: the same start with the fixed downward camera.
* ``moving-deck``: the full pad on the deck of SITL's simulated ship (``SIM_SHIP_*``; a 200 m circle at 1-2
  m/s, a deck 5 m in radius), the vehicle following it 3 m off the pad, then LAND from 10 m with
  AC_PrecLand's moving-target option (``PLND_OPTIONS`` 1); the touchdown error is from the pad where the
  ship is at touchdown (``padpose.sitl.ship``).

Baselines, run on the same seeds: ``padpose`` (the camera and padpose's flight loop send LANDING_TARGET),
``perfect`` (SITL's own simulated precision-landing sensor, ``PLND_TYPE 4``, fed from the true state: the
floor padpose is measured against) and ``none`` (precision landing off: GPS alone). The baselines need no
camera, so they can run sped up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .autopilot import ne_offset_m, offset_latlon

BASELINES = ("padpose", "perfect", "none")


@dataclass(frozen=True)
class Scenario:
    name: str
    pad: str = "paper"               # pad preset or pad file (padpose sitl --pad)
    start_alt_m: float = 20.0        # height the LAND starts from
    start_offset_m: float = 3.0      # horizontal distance from the pad (in the GPS sense) at LAND
    gps_offset_m: tuple = (0.0, 0.0)  # range of the GPS error's size (random bearing)
    wind_m_s: float = 0.0
    wind_turbulence: float = 0.0
    pad_distance_m: float = 12.0     # the pad's distance from home
    touchdown_m: tuple = (0.0, 0.0)  # the pad file's touchdown_m: where to land in the pad frame (x, y)
    gimbal: bool = False             # the camera is on a simulated MAVLink gimbal that padpose points
    ship_speed_m_s: tuple = (0.0, 0.0)  # the moving deck: the pad on SITL's ship, sailing at a speed in this range
    description: str = ""


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("calm", description="full pad, LAND from 20 m, no wind, true GPS"),
    Scenario("gps-offset", gps_offset_m=(2.0, 3.0), description="GPS off by 2-3 m"),
    Scenario("wind", wind_m_s=5.0, wind_turbulence=1.0, description="5 m/s wind with turbulence"),
    Scenario("high", start_alt_m=30.0, description="LAND from 30 m"),
    Scenario("quarter-pad", pad="paper_quarter", start_alt_m=10.0, description="0.355 x 0.28 m pad from 10 m"),
    Scenario("short", start_alt_m=10.0, description="full pad, LAND from 10 m"),
    Scenario("offset", start_alt_m=10.0, touchdown_m=(0.45, -0.35),
             description="full pad from 10 m, landing on a point 0.57 m off its centre (touchdown_m)"),
    Scenario("gimbal", start_alt_m=12.0, start_offset_m=16.0, gps_offset_m=(1.0, 2.0), gimbal=True,
             description="LAND from 12 m and 16 m to the side (the pad 53 deg off straight down: outside a fixed "
                         "camera's view), GPS off by 1-2 m; the camera on a MAVLink gimbal padpose points"),
    Scenario("far-start", start_alt_m=12.0, start_offset_m=16.0, gps_offset_m=(1.0, 2.0),
             description="the gimbal scenario's start with the fixed downward camera"),
    Scenario("moving-deck", start_alt_m=10.0, ship_speed_m_s=(1.0, 2.0),
             description="the full pad on SITL's ship sailing at 1-2 m/s, LAND from 10 m following it "
                         "(PLND_OPTIONS moving target)"),
)}


def _exact_neighbours(deg: float, n: int = 3) -> list[float]:
    """The n float32-exact angles (see float32_exact_degrees) on each side of deg."""
    out = []
    for sign in (1, -1):
        c = int(round(deg * 1e7))
        found = 0
        while found < n:
            c += sign
            if int(np.float32(np.float32(c / 1e7) * np.float32(1e7))) == c:
                out.append(c / 1e7)
                found += 1
    return out


def _exact_touchdown(pad_lat, pad_lon, pad_yaw_deg, nominal_xy):
    """Of the float32-exact points near the nominal touchdown point, the nearest to it that lies on the pad
    and at least 0.3 m from its centre: (lat, lon, its pad-frame x, y)."""
    ne = pad_frame_to_ne(nominal_xy, pad_yaw_deg)
    lat0, lon0 = offset_latlon(pad_lat, pad_lon, *ne)
    psi = math.radians(pad_yaw_deg)
    best = None
    for lat in _exact_neighbours(lat0):
        for lon in _exact_neighbours(lon0):
            n, e = ne_offset_m(pad_lat, pad_lon, lat, lon)
            xy = (-math.sin(psi) * n + math.cos(psi) * e, math.cos(psi) * n + math.sin(psi) * e)
            if math.hypot(*xy) < 0.3 or abs(xy[0]) > 0.6 or abs(xy[1]) > 0.5:
                continue
            d = math.hypot(xy[0] - nominal_xy[0], xy[1] - nominal_xy[1])
            if best is None or d < best[0]:
                best = (d, lat, lon, (round(xy[0], 6), round(xy[1], 6)))
    if best is None:
        raise ValueError(f"no float32-exact touchdown point near {nominal_xy} on this pad")
    return best[1], best[2], best[3]


def pad_frame_to_ne(xy, pad_yaw_deg: float) -> np.ndarray:
    """A pad-frame offset (x right, y toward the top edge; the top edge faces pad_yaw_deg from north) as
    north, east metres."""
    x, y = float(xy[0]), float(xy[1])
    psi = math.radians(pad_yaw_deg)
    return np.array([y * math.cos(psi) - x * math.sin(psi), y * math.sin(psi) + x * math.cos(psi)])


def parse_scenarios(text: str) -> list[Scenario]:
    """Comma-separated scenario names; ValueError naming an unknown one."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("no scenario given")
    bad = [n for n in names if n not in SCENARIOS]
    if bad:
        raise ValueError(f"unknown scenario {', '.join(bad)}: known {', '.join(SCENARIOS)}")
    return [SCENARIOS[n] for n in names]


def parse_baselines(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in BASELINES]
    if bad or not names:
        raise ValueError(f"unknown baseline {', '.join(bad) or '(none)'}: known {', '.join(BASELINES)}")
    return names


@dataclass
class LandingPlan:
    """One seeded landing: where the pad and the start point are, and SITL's parameters."""

    scenario: Scenario
    baseline: str
    seed: int
    home: tuple                      # lat, lon, alt, yaw (SITL --home)
    pad_lat: float                   # the pad's true centre, degrees
    pad_lon: float
    pad_ne_m: np.ndarray             # the same from home, north-east m
    pad_yaw_deg: float
    gps_error_ne_m: np.ndarray       # GPS reading minus truth, north-east m
    start_ne_m: np.ndarray           # where the vehicle is sent (in the GPS sense) before LAND, from home
    wind_dir_deg: float
    params: dict = field(default_factory=dict)
    touchdown_lat: float = 0.0       # the point to land on (the pad's centre unless touchdown_m), degrees
    touchdown_lon: float = 0.0
    touchdown_xy: tuple = (0.0, 0.0)  # the same in the pad frame (x right, y top), m: the pad file's touchdown_m


HOME = (-35.363261, 149.165230, 584.0, 0.0)  # ArduPilot's default SITL home (CMAC)


def float32_exact_degrees(deg: float) -> float:
    """The nearest angle d (a whole number of 1e-7 degrees) that survives SITL's float arithmetic exactly:
    its perfect sensor takes the target as float parameters (SIM_PLD_LAT/LON) and computes
    ``int32(lat * 1e7f)`` in float, whose spacing here is 32e-7 degrees of latitude (0.36 m) and 128e-7
    of longitude (1.2 m). At such a d the sensor's target is the pad's centre to the millimetre."""
    x0 = int(round(deg * 1e7))
    for d in range(20000):
        for c in (x0 + d, x0 - d):
            if int(np.float32(np.float32(c / 1e7) * np.float32(1e7))) == c:
                return c / 1e7
    raise ValueError(f"no float32-exact angle near {deg}")


def plan(scenario: Scenario, baseline: str, seed: int, plnd_lag_s: float = 0.05) -> LandingPlan:
    """The landing for (scenario, seed); the same pad, start and errors for every baseline."""
    from .autopilot import EARTH_M_PER_DEG

    rng = np.random.default_rng([seed, 7919])
    bearing = rng.uniform(0, 2 * math.pi)
    pad_ne = scenario.pad_distance_m * np.array([math.cos(bearing), math.sin(bearing)])
    pad_lat, pad_lon = (float32_exact_degrees(v) for v in offset_latlon(HOME[0], HOME[1], *pad_ne))
    pad_ne = ne_offset_m(HOME[0], HOME[1], pad_lat, pad_lon)
    pad_yaw = float(rng.uniform(0, 360))
    # The point to land on: the pad's centre, or near touchdown_m, at a float32-exact point (SITL's sensor
    # aims at it); the pad file then names that point's exact pad-frame coordinates.
    touchdown_xy = (0.0, 0.0)
    td_lat, td_lon = pad_lat, pad_lon
    if any(scenario.touchdown_m):
        td_lat, td_lon, touchdown_xy = _exact_touchdown(pad_lat, pad_lon, pad_yaw, scenario.touchdown_m)
    g = rng.uniform(*scenario.gps_offset_m) if scenario.gps_offset_m[1] > 0 else 0.0
    gb = rng.uniform(0, 2 * math.pi)
    gps_err = g * np.array([math.cos(gb), math.sin(gb)])
    sb = rng.uniform(0, 2 * math.pi)
    start = pad_ne + scenario.start_offset_m * np.array([math.cos(sb), math.sin(sb)])
    wind_dir = float(rng.uniform(0, 360))
    params: dict[str, float] = {
        # Land gently and surely: the defaults of ArduCopter, written out so a reader sees them.
        "LAND_SPEED": 50, "LAND_ALT_LOW": 1000,
        # A downward rangefinder (SITL's analog one, 0-40 m), as ArduPilot's precision-landing setup asks
        # for: AC_PrecLand takes its height above the target from it (without one, SITL's own perfect
        # sensor never became healthy here). The same vehicle for every baseline.
        "RNGFND1_TYPE": 1, "RNGFND1_PIN": 0, "RNGFND1_SCALING": 12.12, "RNGFND1_MAX": 40.0, "SIM_SONAR_SCALE": 12,
    }
    if baseline in ("padpose", "perfect"):
        params.update({"PLND_ENABLED": 1, "PLND_TYPE": 1 if baseline == "padpose" else 4, "PLND_EST_TYPE": 1})
        if baseline == "padpose":
            params["PLND_LAG"] = plnd_lag_s
        else:  # SITL's simulated sensor, looking at the pad's true position
            params.update({"SIM_PLD_ENABLE": 1, "SIM_PLD_LAT": td_lat, "SIM_PLD_LON": td_lon, "SIM_PLD_HEIGHT": 0,
                           "SIM_PLD_ALT_LMT": 60, "SIM_PLD_DIST_LMT": 30})
    else:
        params["PLND_ENABLED"] = 0
    if scenario.ship_speed_m_s[1] > 0:
        # The ship starts at home with the vehicle on its deck; the pad is its centre (start_ne_m is then the
        # vehicle's offset from the ship when LAND starts).
        ship_speed = float(rng.uniform(*scenario.ship_speed_m_s))
        params.update({"SIM_SHIP_ENABLE": 1, "SIM_SHIP_SPEED": ship_speed, "SIM_SHIP_PSIZE": 200,
                       "SIM_SHIP_DSIZE": 5})
        start = scenario.start_offset_m * np.array([math.cos(sb), math.sin(sb)])
        if baseline in ("padpose", "perfect"):
            params["PLND_OPTIONS"] = 1  # the target moves
        if baseline == "perfect":
            for k in ("SIM_PLD_LAT", "SIM_PLD_LON"):
                params.pop(k, None)
            params["SIM_PLD_SHIP"] = 1
    if scenario.gimbal:
        # ArduPilot manages a MAVLink gimbal v2 device on SERIAL2 (padpose.sitl.gimbal simulates it), pointing
        # straight down (its neutral) until padpose asks for other angles.
        params.update({"MNT1_TYPE": 6, "SERIAL2_PROTOCOL": 2, "MNT1_DEFLT_MODE": 1, "MNT1_NEUTRAL_Y": -90,
                       "MNT1_PITCH_MIN": -90, "MNT1_PITCH_MAX": 0})
    if g > 0:
        lat0 = HOME[0]
        params["SIM_GPS1_GLTCH_X"] = gps_err[0] / EARTH_M_PER_DEG
        params["SIM_GPS1_GLTCH_Y"] = gps_err[1] / (EARTH_M_PER_DEG * math.cos(math.radians(lat0)))
    if scenario.wind_m_s > 0:
        params.update({"SIM_WIND_SPD": scenario.wind_m_s, "SIM_WIND_DIR": wind_dir,
                       "SIM_WIND_TURB": scenario.wind_turbulence})
    return LandingPlan(scenario, baseline, seed, HOME, pad_lat, pad_lon, pad_ne, pad_yaw, gps_err, start, wind_dir, params,
                       td_lat, td_lon, touchdown_xy)


__all__ = ["Scenario", "SCENARIOS", "BASELINES", "LandingPlan", "plan", "parse_scenarios", "parse_baselines", "HOME",
           "pad_frame_to_ne"]
