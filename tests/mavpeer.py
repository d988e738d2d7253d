"""A pymavlink peer that plays the autopilot for the flight-loop tests (run as its own process).

It streams HEARTBEAT (1 Hz), ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT (50 Hz) of the
simulated descent :func:`truth_state`, answers TIMESYNC on its own boot clock, and writes every
LANDING_TARGET it receives (with its fields and receive time) as a JSON line to --out, and every packet of
a message its dialect does not know (TARGET_RELATIVE, of the development dialect) as its raw bytes.

    python tests/mavpeer.py --url udpin:127.0.0.1:PORT --t0 UNIX --out received.jsonl
        [--duration S] [--bad-attitude A,B[,nan|inf|huge]] [--faults] [--mode LAND | --mode LOITER,1.2,LAND,2.0,LOITER] [--autopilot px4]
        [--signing-key HEX]

--t0: the Unix time of trajectory time 0 (frame 0's capture time), or ``auto``: the peer's first answered
  TIMESYNC + 1.5 s (written as a line ``{"event": "t0", "t0": T}``), so that however long a loaded machine takes
  to start the peer and the link, the peer streams and the link is in sync before frame 0 (until then the
  trajectory time is negative); or ``@PATH``: the time written in the file PATH once it appears (acknowledged
  by the same line), for a test that must know it before it starts the link.
--bad-attitude A,B[,KIND]: between trajectory times A and B the ATTITUDE stream carries NaN roll and pitch
  (KIND nan, the default), an infinite roll (inf), a yaw of 1e30 with roll and pitch fine (huge).
--faults: all along, garbage datagrams (random bytes) and ATTITUDE packets with a broken CRC between the
  good ones, and every 0.5 s one ATTITUDE whose yaw jumps by 90 deg (a sample no vehicle can have).
--mode M0[,T1,M1[,T2,M2...]]: the flight mode in the HEARTBEAT (M0, then M1 from trajectory time T1 on,
  ...; a change is announced at once). --autopilot: ardupilot (copter custom_mode numbers) or px4 (main/sub mode).
--signing-key: the 32-byte key as 64 hex characters; outgoing messages are signed, unsigned or badly
  signed incoming ones are rejected (each unsigned TIMESYNC rejected is a line ``{"event": "rejected_unsigned",
  "msg": "TIMESYNC"}``). Each LANDING_TARGET line has ``signed``, ``link_id`` and ``raw`` (the packet, hex) so a
  test can check the signature itself.

What the peer itself did, for the tests' bounds (it plays in real time, and a loaded machine can stall it):
a gap of more than 0.1 s between two of its ATTITUDE sends is a line ``{"event": "attitude_gap", "from": T, "to": T}``
(Unix times); on SIGTERM it writes ``{"event": "sent", "attitude": N, "bad_attitude": M}`` (the ATTITUDE packets
it sent with a good CRC once it had heard from the loop (a udpin peer sends to nowhere before), and of those the
ones a link must refuse: the --bad-attitude window's and the jumps).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time

import numpy as np

os.environ["MAVLINK20"] = "1"

# The descent, in the pad NED frame (= local NED here: the pad's +y points north).
FPS = 10.0
PAD_NED = np.array([3.0, -2.0, 0.0])          # pad centre in local NED, m
R_NED_PAD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
HOME = (47.3977, 8.5456)                       # lat, lon of local NED origin
MOUNT = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
T0_LEAD_S = 1.5                                # --t0 auto: frame 0 this long after the first TIMESYNC answered


def truth_state(t: float):
    """Vehicle state at trajectory time t (s): roll, pitch, yaw (rad), camera position in the pad frame (m),
    velocity in the pad frame (m/s)."""
    h = 9.0 - 1.2 * t
    x = 0.6 - 0.15 * t
    y = -0.4 + 0.1 * t
    roll = math.radians(4.0) * math.sin(2 * math.pi * 0.4 * t)
    pitch = math.radians(3.0) * math.cos(2 * math.pi * 0.3 * t)
    yaw = 0.35 + 0.05 * t
    return roll, pitch, yaw, np.array([x, y, h]), np.array([-0.15, 0.1, -1.2])


def body_rates(t: float):
    """The vehicle's body rates (p, q, r) rad/s at trajectory time t: ATTITUDE's rollspeed, pitchspeed,
    yawspeed, from the derivative of truth_state's angles."""
    roll, pitch, _, _, _ = truth_state(t)
    dr = math.radians(4.0) * 2 * math.pi * 0.4 * math.cos(2 * math.pi * 0.4 * t)
    dp = -math.radians(3.0) * 2 * math.pi * 0.3 * math.sin(2 * math.pi * 0.3 * t)
    dy = 0.05
    return (dr - dy * math.sin(pitch), dp * math.cos(roll) + dy * math.sin(roll) * math.cos(pitch),
            -dp * math.sin(roll) + dy * math.cos(roll) * math.cos(pitch))


def rot_zyx(yaw, pitch, roll):
    cy, sy, cp, sp, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def truth_frame(t: float):
    """Per-frame truth: R_pad_cam, position_m (camera in the pad frame), the vehicle NED position, the
    pad centre in the camera frame and in body FRD."""
    roll, pitch, yaw, pos_pad, _ = truth_state(t)
    R_ned_body = rot_zyx(yaw, pitch, roll)
    R_pad_cam = R_NED_PAD.T @ R_ned_body @ MOUNT
    t_cam_pad = -R_pad_cam.T @ pos_pad
    vehicle_ned = PAD_NED + R_NED_PAD @ pos_pad
    return {"R_pad_cam": R_pad_cam, "position_m": pos_pad, "vehicle_ned": vehicle_ned,
            "t_cam_pad": t_cam_pad, "t_body": MOUNT @ t_cam_pad, "rpy": (roll, pitch, yaw)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--t0", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--bad-attitude", default="")
    ap.add_argument("--faults", action="store_true")
    ap.add_argument("--mode", default="LAND")
    ap.add_argument("--signing-key", default="")
    ap.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    a = ap.parse_args(argv)
    auto_t0 = a.t0 == "auto"
    t0_file = a.t0[1:] if a.t0.startswith("@") else None
    a.t0 = time.time() + 3600.0 if auto_t0 or t0_file else float(a.t0)
    from pymavlink import mavutil

    mav = mavutil.mavlink
    boot0 = time.time()
    conn = mavutil.mavlink_connection(a.url, source_system=1, source_component=1, input=True)
    out = open(a.out, "a", encoding="utf-8")

    def note(**kw):
        out.write(json.dumps(kw) + "\n")
        out.flush()

    def refuse_unsigned(_mav, msg_id):
        if msg_id == mav.MAVLINK_MSG_ID_TIMESYNC:
            note(event="rejected_unsigned", msg="TIMESYNC", t=time.time())
        return False

    if a.signing_key:
        key = bytes.fromhex(a.signing_key.strip())
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=refuse_unsigned)
    sent = {"attitude": 0, "bad_attitude": 0}

    stopping = []

    def on_term(*_):
        # only noted here: the loop stops at its next turn, so that a packet is never sent and left uncounted
        stopping.append(True)
    signal.signal(signal.SIGTERM, on_term)
    bad_parts = a.bad_attitude.split(",") if a.bad_attitude else []
    bad = [float(x) for x in bad_parts[:2]] if bad_parts else None
    bad_kind = bad_parts[2] if len(bad_parts) > 2 else "nan"
    rng = np.random.default_rng(1)
    next_jump = 0.0
    sched = a.mode.split(",")  # M0[,T1,M1[,T2,M2 ...]]
    switches = [(float(sched[i]), sched[i + 1]) for i in range(1, len(sched) - 1, 2)]

    def mode_at(tt):
        m = sched[0]
        for t_switch, m_next in switches:
            if tt >= t_switch:
                m = m_next
        return m
    copter = {"LAND": 9, "RTL": 6, "LOITER": 5, "GUIDED": 4}
    px4 = {"LAND": (4, 6), "RTL": (4, 5), "LOITER": (4, 3), "MISSION": (4, 4), "POSCTL": (3, 0)}

    def heartbeat(mode):
        flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
        if a.autopilot == "px4":
            main, sub = px4[mode]
            conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, flags, (main << 16) | (sub << 24),
                                    mav.MAV_STATE_ACTIVE)
        else:
            conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, copter[mode],
                                    mav.MAV_STATE_ACTIVE)

    note(peer_boot0=boot0, pid=os.getpid())
    next_att = next_hb = 0.0
    last_att = None
    last_mode = None
    heard = False
    synced = False
    end = time.time() + a.duration
    while time.time() < end and not stopping:
        if t0_file and os.path.exists(t0_file):
            text = open(t0_file, encoding="utf-8").read().strip()
            if text:
                a.t0 = float(text)
                t0_file = None
                note(event="t0", t0=a.t0)
        now = time.time()
        boot_ms = int((now - boot0) * 1000)
        mode = mode_at(now - a.t0)
        if now >= next_hb or mode != last_mode:
            heartbeat(mode)
            last_mode = mode
            next_hb = now + 1.0
        if now >= next_att:
            # before time 0 is chosen the vehicle hovers in the state it starts the trajectory from (T0_LEAD_S
            # before time 0), so the first samples are those the trajectory then continues from
            held = now - a.t0 < -T0_LEAD_S
            tt = max(now - a.t0, -T0_LEAD_S)
            roll, pitch, yaw, pos, vel = truth_state(tt)
            if held:
                vel = np.zeros(3)
            if last_att is not None and now - last_att > 0.1:
                note(event="attitude_gap", **{"from": last_att, "to": now})
            last_att = now
            if bad and bad[0] <= tt <= bad[1]:
                sent["bad_attitude"] += heard
                if bad_kind == "inf":
                    roll = float("inf")
                elif bad_kind == "huge":
                    yaw = 1e30
                else:
                    roll = pitch = float("nan")
            if a.faults:
                conn.write(bytes(rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8)))  # garbage
                m = conn.mav.attitude_encode(boot_ms, 0.5, -0.5, 2.0, 0.0, 0.0, 0.0)  # wrong values, broken CRC
                buf = bytearray(m.pack(conn.mav))
                buf[-1] ^= 0x5A
                conn.write(bytes(buf))
                if now >= next_jump:
                    next_jump = now + 0.5
                    conn.mav.attitude_send(boot_ms, roll, pitch, yaw + math.pi / 2, 0.0, 0.0, 0.0)  # a 90 deg jump
                    sent["attitude"] += heard
                    sent["bad_attitude"] += heard
                    boot_ms += 1
            conn.mav.attitude_send(boot_ms, roll, pitch, yaw, *((0.0, 0.0, 0.0) if held else body_rates(tt)))
            sent["attitude"] += heard
            fr = truth_frame(tt)
            v_ned = R_NED_PAD @ vel
            n, e, d = fr["vehicle_ned"]
            conn.mav.local_position_ned_send(boot_ms, n, e, d, v_ned[0], v_ned[1], v_ned[2])
            lat = HOME[0] + n / 111320.0
            lon = HOME[1] + e / (111320.0 * math.cos(math.radians(HOME[0])))
            conn.mav.global_position_int_send(boot_ms, int(lat * 1e7), int(lon * 1e7), int(-d * 1000),
                                              int(-d * 1000), 0, 0, 0, 0)
            # a fixed 50 Hz schedule (now + 0.02 drifted to ~30 Hz under load); skip ahead after a long stall
            next_att = max(next_att + 0.02, now - 0.1)
        msg = conn.recv_match(blocking=True, timeout=0.005)
        if msg is not None and not heard:
            heard = True
            next_hb = 0.0  # first contact (a udpin peer only now knows where to send): announce the mode at once
        while msg is not None:
            t = msg.get_type()
            if t == "TIMESYNC" and msg.tc1 == 0:
                conn.mav.timesync_send(int((time.time() - boot0) * 1e9), msg.ts1)
                if not synced:
                    synced = True
                    if auto_t0:
                        a.t0 = time.time() + T0_LEAD_S
                        note(event="t0", t0=a.t0)
                    note(event="first_timesync", t=time.time())
            elif t == "LANDING_TARGET":
                d = msg.to_dict()
                d["q"] = list(d["q"])
                d["t_rx"] = time.time()
                d["signed"] = bool(getattr(msg, "_signed", False))
                d["link_id"] = getattr(msg, "_link_id", None)
                d["raw"] = bytes(msg.get_msgbuf()).hex()
                out.write(json.dumps(d) + "\n")
                out.flush()
            elif t.startswith("UNKNOWN_"):
                # A message this dialect does not know (TARGET_RELATIVE): the packet, for the test to decode.
                out.write(json.dumps({"mavpackettype": "UNKNOWN", "t_rx": time.time(),
                                      "raw": bytes(msg.get_msgbuf()).hex()}) + "\n")
                out.flush()
            msg = conn.recv_match(blocking=False)
    if stopping:
        note(event="sent", **sent)
    out.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
