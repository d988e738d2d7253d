"""A fake autopilot for ``padpose run`` on a simulated flight: plays the vehicle of a ``padpose demo`` run.

    python -m padpose.sim.autopilot --flight out/demo/frames.jsonl --t0 T0 [--url udpin:127.0.0.1:14550]
    padpose run --source out/demo/frames --fps 10 --start-time T0

(``--t0 +S`` instead: frame 0 S seconds after the autopilot is up; it prints ``T0=...`` on stderr.)

It is the autopilot side of the link, over pymavlink: HEARTBEAT (1 Hz, an ArduCopter in LAND), and at
``--rate`` Hz the flight's ATTITUDE (with its body rates), LOCAL_POSITION_NED and GLOBAL_POSITION_INT at the
current time, interpolated between the frames of ``frames.jsonl`` (the attitude by the cubic through the frames'
attitudes and rates) (``t`` = now - T0: frame 0 at T0, as
``padpose run --start-time T0`` stamps it); it answers TIMESYNC on its own boot clock and accepts the
loop's MAV_CMD_SET_MESSAGE_INTERVAL (the streams already come at ``--rate``). Local NED has its
origin at the pad's centre with N = the pad's +y and E = its +x (the demo's "pad NED"). Each
LANDING_TARGET it receives is compared with the truth at the time the message describes: the pad centre
in body FRD (ArduPilot's MAV_FRAME_BODY_FRD), and the summary gives the error in % of the distance.
It stops ``--linger`` seconds after the flight's last frame. Not a flight controller: it does not fly
toward the target (``padpose sitl`` lands a real ArduPilot).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from ..link import body_rates, hermite
from .render import DEFAULT_MOUNT  # R_body_cam, camera straight down

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2, as the flight loop speaks it

HOME = (47.3977, 8.5456)          # lat, lon of the local NED origin (the pad), degrees
COPTER_LAND = 9                   # ArduCopter's custom_mode for LAND
COAST_S = 1.0                     # how long the vehicle flies on at its velocity past either end of the flight, s


class Flight:
    """The vehicle's true state over time, from a ``padpose demo`` ``frames.jsonl``."""

    def __init__(self, path):
        with open(path, encoding="utf-8") as f:
            recs = [json.loads(line) for line in f if line.strip()]
        recs = [r for r in recs if "true" in r and "true_rpy_deg" in r]
        if len(recs) < 2:
            raise ValueError(f"{path}: needs two or more frames with 'true' and 'true_rpy_deg' "
                             "(a frames.jsonl from padpose demo)")
        self.t = np.array([r["t"] for r in recs], float)
        self.pos = np.array([r["true"] for r in recs], float)              # camera in the pad frame
        rpy = np.radians(np.array([r["true_rpy_deg"] for r in recs], float))
        rpy[:, 2] = np.unwrap(rpy[:, 2])
        self.rpy = rpy
        self.rpy_rate = np.stack([np.gradient(rpy[:, k], self.t) for k in range(3)], axis=1)

    @property
    def end(self) -> float:
        return float(self.t[-1])

    def _attitude(self, tt: float):
        """(roll, pitch, yaw) and their rates at time tt within the flight: the cubic through the frames'
        attitudes with their rates (central differences), so the attitude turns smoothly, as a vehicle's does."""
        k = int(np.clip(np.searchsorted(self.t, tt), 1, len(self.t) - 1))
        h = max(1e-9, float(self.t[k] - self.t[k - 1]))
        s = float(np.clip((tt - self.t[k - 1]) / h, 0.0, 1.0))
        rpy, slope = hermite(self.rpy[k - 1], self.rpy[k], self.rpy_rate[k - 1] * h, self.rpy_rate[k] * h, s)
        return rpy, slope / h

    def body_rates(self, t: float) -> tuple[float, float, float]:
        """The vehicle's body rates (p, q, r) rad/s at time t (ATTITUDE's rollspeed, pitchspeed, yawspeed);
        zero where the attitude is held."""
        tt = float(np.clip(t, self.t[0], self.t[-1]))
        if tt != t:
            return 0.0, 0.0, 0.0
        (roll, pitch, _), rates = self._attitude(tt)
        return tuple(float(x) for x in body_rates(roll, pitch, *rates))

    def at(self, t: float):
        """(roll, pitch, yaw) radians, the camera position in the pad frame and its velocity, at time t.
        Up to ``COAST_S`` past either end the vehicle flies on at its velocity there (attitude held): the loop
        rightly predicts its last frame's target to the instant it sends it, up to ``gates.max_age_s`` later,
        and the truth then is where the vehicle has flown on to. Further out the vehicle is held."""
        tt = float(np.clip(t, self.t[0], self.t[-1]))
        rpy, _ = self._attitude(tt)
        pos = np.array([np.interp(tt, self.t, self.pos[:, k]) for k in range(3)])
        k = int(np.clip(np.searchsorted(self.t, tt), 1, len(self.t) - 1))
        vel = (self.pos[k] - self.pos[k - 1]) / max(1e-9, self.t[k] - self.t[k - 1])
        past = t - tt  # < 0 before the first frame, > 0 after the last, else 0
        pos = pos + vel * float(np.clip(past, -COAST_S, COAST_S))
        if abs(past) > COAST_S:
            vel = np.zeros(3)
        return rpy, pos, vel

    def target_body(self, t: float, mount=DEFAULT_MOUNT) -> np.ndarray:
        """The pad centre relative to the camera in body FRD at time t, m (what LANDING_TARGET carries)."""
        from .render import pose_from_attitude

        (roll, pitch, yaw), pos, _ = self.at(t)
        R, C = pose_from_attitude(pos[2], pos[0], pos[1], yaw, pitch, roll, mount=mount)
        return np.asarray(mount) @ (-(R.T @ C))


def pad_to_ned(v) -> np.ndarray:
    """A pad-frame vector in local NED (N = pad +y, E = pad +x, D = -pad z)."""
    return np.array([v[1], v[0], -v[2]], float)


def compare(received: list[dict], flight: Flight, boot0: float, t0: float) -> dict:
    """Each received LANDING_TARGET against the truth at the time it describes; errors in % of the distance."""
    errs, worst = [], None
    for m in received:
        t_local = m["time_usec"] * 1e-6 + boot0  # ArduPilot's convention: the autopilot's boot clock
        truth = flight.target_body(t_local - t0)
        dist = float(np.linalg.norm(truth))
        errs.append(100.0 * float(np.linalg.norm(np.array([m["x"], m["y"], m["z"]]) - truth)) / dist)
        if errs[-1] == max(errs):
            worst = {"t": round(t_local - t0, 4), "age_s": round(m.get("t_rx", t_local) - t_local, 4),
                     "got": [round(m[k], 4) for k in "xyz"], "truth": [round(float(v), 4) for v in truth]}
    out = {"received": len(received)}
    if errs:
        out.update(err_median_pct=round(float(np.median(errs)), 3), err_max_pct=round(float(np.max(errs)), 3),
                   worst=worst)
    return out


def serve(flight: Flight, url: str, t0: float, rate_hz: float = 100.0, linger_s: float = 3.0, out=None,
          say=print) -> dict:
    """Plays the flight until ``linger_s`` after its last frame; returns the comparison (:func:`compare`)."""
    from pymavlink import mavutil

    mav = mavutil.mavlink
    boot0 = time.time()
    conn = mavutil.mavlink_connection(url, source_system=1, source_component=1, input=True)
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    received: list[dict] = []
    next_hb = next_state = 0.0
    end = t0 + flight.end + linger_s
    heard = False
    try:
        while time.time() < end:
            now = time.time()
            boot_ms = int((now - boot0) * 1000)
            if now >= next_hb:
                conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, COPTER_LAND,
                                        mav.MAV_STATE_ACTIVE)
                next_hb = now + 1.0
            if now >= next_state:
                (roll, pitch, yaw), pos, vel = flight.at(now - t0)
                conn.mav.attitude_send(boot_ms, roll, pitch, yaw, *flight.body_rates(now - t0))
                n, e, d = pad_to_ned(pos)
                vn, ve, vd = pad_to_ned(vel)
                conn.mav.local_position_ned_send(boot_ms, n, e, d, vn, ve, vd)
                lat = HOME[0] + n / 111320.0
                lon = HOME[1] + e / (111320.0 * math.cos(math.radians(HOME[0])))
                conn.mav.global_position_int_send(boot_ms, int(lat * 1e7), int(lon * 1e7), int(-d * 1000),
                                                  int(-d * 1000), 0, 0, 0, 0)
                next_state = max(next_state + 1.0 / rate_hz, now - 0.1)
            msg = conn.recv_match(blocking=True, timeout=0.005)
            if msg is not None and not heard:
                heard = True
                next_hb = 0.0  # a udpin peer learns where to send only now: announce the mode at once
                say("fake autopilot: the flight loop is connected")
            while msg is not None:
                kind = msg.get_type()
                if kind == "TIMESYNC" and msg.tc1 == 0:
                    conn.mav.timesync_send(int((time.time() - boot0) * 1e9), msg.ts1)
                elif kind == "COMMAND_LONG":  # the loop asks for its streams: they already come at rate_hz
                    ok = msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
                    conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_UNSUPPORTED)
                elif kind == "LANDING_TARGET":
                    d = msg.to_dict()
                    d["q"] = list(d["q"])
                    d["t_rx"] = time.time()
                    received.append(d)
                    if out is not None:
                        out.write(json.dumps(d) + "\n")
                        out.flush()
                msg = conn.recv_match(blocking=False)
    finally:
        conn.close()
    return compare(received, flight, boot0, t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m padpose.sim.autopilot",
        description="A fake autopilot that plays the vehicle of a padpose demo flight (HEARTBEAT in LAND, ATTITUDE "
                    "and positions at the current time, TIMESYNC) and checks each LANDING_TARGET it receives "
                    "against the truth.",
        epilog="Example (two shells, the same T0, a few seconds ahead):\n"
               "  T0=$(( $(date +%s) + 5 ))\n"
               "  python -m padpose.sim.autopilot --flight out/demo/frames.jsonl --t0 $T0 &\n"
               "  padpose run --source out/demo/frames --fps 10 --start-time $T0",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flight", default="out/demo/frames.jsonl", help="a padpose demo frames.jsonl (default %(default)s)")
    ap.add_argument("--t0", default=None,
                    help="Unix time of the flight's first frame: padpose run's --start-time; or +S: S seconds after "
                         "this autopilot is up and listening (it prints 'T0=...' on stderr; default +5)")
    ap.add_argument("--url", default="udpin:127.0.0.1:14550",
                    help="where to listen (default %(default)s: padpose run's default --mavlink udpout:127.0.0.1:14550)")
    ap.add_argument("--rate", type=float, default=100.0,
                    help="ATTITUDE and position messages per second (default 100: what the flight loop asks for)")
    ap.add_argument("--linger", type=float, default=3.0, help="seconds to stay after the last frame (default 3)")
    ap.add_argument("--out", default=None, help="write each LANDING_TARGET received as a JSON line to this file")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    a = ap.parse_args(argv)
    try:
        from pymavlink import mavutil  # noqa: F401 - imported before T0 is chosen: it takes seconds on a loaded machine
    except ImportError:
        print("padpose.sim.autopilot: needs pymavlink (pip install pymavlink)", file=sys.stderr)
        return 2
    t0_arg = "+5" if a.t0 is None else str(a.t0).strip()
    try:
        lead = float(t0_arg[1:]) if t0_arg.startswith("+") else None
        t0 = None if lead is not None else float(t0_arg)
    except ValueError:
        print(f"padpose.sim.autopilot: --t0 {t0_arg!r} is neither a Unix time nor +SECONDS", file=sys.stderr)
        return 2
    if not math.isfinite(lead if lead is not None else t0) or (lead is not None and lead < 0):
        print(f"padpose.sim.autopilot: --t0 {t0_arg!r} must be a finite Unix time or +SECONDS >= 0", file=sys.stderr)
        return 2
    try:
        flight = Flight(a.flight)
    except (OSError, ValueError) as exc:
        print(f"padpose.sim.autopilot: {exc}", file=sys.stderr)
        return 2
    if not a.rate > 0 or not a.linger >= 0:
        print("padpose.sim.autopilot: --rate must be positive and --linger not negative", file=sys.stderr)
        return 2
    if t0 is None:
        t0 = round(time.time() + lead, 3)
    print(f"fake autopilot: {a.url}, flight {a.flight} ({len(flight.t)} frames, {flight.end:.1f} s), "
          f"frame 0 at T0={t0:.3f}", file=sys.stderr, flush=True)
    out = open(a.out, "w", encoding="utf-8") if a.out else None
    try:
        res = serve(flight, a.url, t0, a.rate, a.linger, out, say=lambda s: print(s, file=sys.stderr, flush=True))
    except KeyboardInterrupt:
        return 130
    finally:
        if out is not None:
            out.close()
    if a.json:
        print(json.dumps(res))
    elif res["received"]:
        print(f"fake autopilot: {res['received']} LANDING_TARGET received; target position error median "
              f"{res['err_median_pct']:.2f} % of the distance (max {res['err_max_pct']:.2f} %)")
    else:
        print("fake autopilot: no LANDING_TARGET received")
    return 0


if __name__ == "__main__":
    sys.exit(main())
