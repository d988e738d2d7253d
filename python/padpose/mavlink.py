"""The MAVLink side of the flight loop (pymavlink, MAVLink 2).

:class:`MavLink` owns one connection to the autopilot (serial ``/dev/serial0,921600``, ``udpout:``,
``udpin:``, ``tcp:``, ``tcpin:``). A background thread receives, keeps short histories of
ATTITUDE / ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and DISTANCE_SENSOR,
answers and sends TIMESYNC, sends a HEARTBEAT as an onboard computer once a second, and reopens the
connection when the link goes quiet (``link_timeout_s``) or fails.

Clocks: the loop's clock is the Unix wall clock of this computer (frames are stamped on it).
Autopilot messages carry ``time_boot_ms``; TIMESYNC round trips (twice a second) give the offset of
the autopilot's boot clock from the local one and its drift (:class:`padpose.clocksync.ClockSync`),
so they are placed on the local clock exactly; before the first round trip the receive time stands in. Attitude and position at a frame's capture time are
interpolated between the two samples around it (yaw unwrapped), never just "the latest".

LANDING_TARGET (:func:`padpose.targets.landing_target_fields`):
* ``ardupilot``: MAV_FRAME_BODY_FRD, ``position_valid = 1``, x/y/z = the pad centre relative to the
  camera in body FRD, rotated by the mount only (ArduPilot removes the attitude itself); also
  angle_x/angle_y (rad) and distance (m); ``time_usec`` = the instant the values describe (the send
  time, or the newest attitude sample when that is older; the filter predicts to it) on the autopilot's
  clock.
* ``px4``: MAV_FRAME_LOCAL_NED, x/y/z = the absolute target position (vehicle local position +
  attitude-rotated offset); ``time_usec`` = that instant on this computer's clock (PX4 maps it with
  its own TIMESYNC estimate, which our replies to its requests feed).
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from .clocksync import ClockSync
from .link import AttitudeSample, History, LinkState  # noqa: F401 - re-exported: the link's value types
from .gimbal import FLAG_YAW_IN_EARTH_FRAME, quat_ok
from .options import option
from .streams import StreamKeeper, default_needs, warning_text

MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported anywhere: MAVLink 2 (signing, extensions)


def _mavutil():
    try:
        from pymavlink import mavutil  # noqa: PLC0415 - heavy optional dependency
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(f"padpose MAVLink needs pymavlink: pip install pymavlink ({exc})") from exc
    return mavutil


def quat_to_euler(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) radians, ZYX, of a unit quaternion w, x, y, z (MAVLink order)."""
    roll = math.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    s = max(-1.0, min(1.0, 2 * (q0 * q2 - q3 * q1)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


MAX_LOCAL_M = 1e6        # a local position or velocity component beyond this is not one a vehicle has, m
MAX_BODY_RATE = 35.0     # rad/s (2000 deg/s, a gyro's full scale): an attitude change faster than this is not real
MAX_JUMP_WINDOW_S = 0.02 # ... judged over at most this long a gap (a 50 Hz stream's): after a longer gap (a stall, a
                         # lost datagram) one sample may not move further than 0.75 rad; a real turn that did is
                         # taken when three samples agree (MavLink's jump rule), a one-sample spike never


def attitude_sample_ok(rpy, prev=None, t: float | None = None) -> bool:
    """Whether an ATTITUDE sample (roll, pitch, yaw radians) can be believed: finite; roll and yaw within
    one turn either way (autopilots send [-pi, pi] or [0, 2 pi)), pitch within +-pi/2; and, against the
    previous sample received (``prev`` = (t, roll, pitch, yaw)), no change faster than ``MAX_BODY_RATE`` over the
    gap, the gap counted as at most ``MAX_JUMP_WINDOW_S``.
    A value that is not a valid angle is refused, never wrapped into one."""
    roll, pitch, yaw = (float(x) for x in rpy)
    if not all(math.isfinite(x) for x in (roll, pitch, yaw)):
        return False
    if abs(roll) > 2 * math.pi + 1e-6 or abs(yaw) > 2 * math.pi + 1e-6 or abs(pitch) > 0.5 * math.pi + 1e-6:
        return False
    if prev is not None and t is not None:
        dt = abs(t - prev[0])  # either order: a datagram may overtake another; the same instant: within 0.05 rad
        p = prev[1:]
        if all(math.isfinite(x) and abs(x) <= 2 * math.pi + 1e-6 for x in p):
            for a, b in zip((roll, pitch, yaw), p):
                d = abs((a - b + math.pi) % (2 * math.pi) - math.pi)
                if d > MAX_BODY_RATE * min(dt, MAX_JUMP_WINDOW_S) + 0.05:
                    return False
    return True


def _agree(a, b) -> bool:
    """Whether two attitude samples (t, roll, pitch, yaw), in either order, can both be true."""
    first, second = (a, b) if a[0] <= b[0] else (b, a)
    return attitude_sample_ok(second[1:], first, second[0])


def load_signing_key(path: str) -> bytes:
    """The 32-byte MAVLink 2 signing key in a file.

    * 64 hex characters (surrounding white space ignored): the key itself;
    * exactly 32 bytes: the raw key;
    * anything else: a passphrase (UTF-8, one trailing newline ignored), hashed with SHA-256 as
      MAVProxy's ``signing setup PASSPHRASE`` does, so the same passphrase gives the same key on the
      ground station. A 32-character passphrase needs its newline, or it is read as a raw key.
    """
    import hashlib

    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise ValueError(f"signing key file {path}: cannot be read ({exc.strerror or exc})") from exc
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == 32:
        return data
    phrase = data[:-1] if data.endswith(b"\n") else data
    phrase = phrase[:-1] if phrase.endswith(b"\r") else phrase
    if not phrase:
        raise ValueError(f"signing key file {path}: empty (need 64 hex characters, 32 raw bytes or a passphrase)")
    try:
        phrase.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"signing key file {path}: {len(data)} bytes that are neither a key (64 hex characters "
                         "or 32 raw bytes) nor a UTF-8 passphrase") from exc
    return hashlib.sha256(phrase).digest()


# Flight modes that mean "landing now" (activation.modes): ArduPilot copter custom_mode numbers, and PX4's
# custom_mode = main mode in bits 16-23, sub-mode in bits 24-31 (px4_custom_mode.h).
ARDUCOPTER_MODES = {9: "LAND", 6: "RTL", 5: "LOITER", 4: "GUIDED", 3: "AUTO", 0: "STABILIZE", 2: "ALT_HOLD",
                    16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}
PX4_MAIN_AUTO = 4
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
                9: "PRECLAND"}
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
_COPTER_TYPES = (2, 3, 4, 13, 14, 15, 29)  # MAV_TYPE_QUADROTOR, COAXIAL, HELICOPTER, HEXA, OCTO, TRICOPTER, DODECA


def flight_mode_name(autopilot: int, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode of a HEARTBEAT as a name ("LAND", "RTL", ...), from the numbers each autopilot
    documents: ArduPilot copter custom_mode (LAND = 9, RTL = 6); PX4 main mode AUTO = 4 with sub-mode
    LAND = 6, RTL = 5 (so PX4's AUTO.LAND is "LAND"). "" when no custom mode is flagged; otherwise
    ``MODE(n)`` for a number not in the tables."""
    if not base_mode & 1:  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return ""
    if autopilot == 3 and vehicle_type in _COPTER_TYPES:  # MAV_AUTOPILOT_ARDUPILOTMEGA
        return ARDUCOPTER_MODES.get(int(custom_mode), f"MODE({int(custom_mode)})")
    if autopilot == 12:  # MAV_AUTOPILOT_PX4
        main = (int(custom_mode) >> 16) & 0xFF
        sub = (int(custom_mode) >> 24) & 0xFF
        if main == PX4_MAIN_AUTO:
            return PX4_AUTO_SUB.get(sub, f"AUTO({sub})")
        return PX4_MAIN.get(main, f"MODE({main})")
    return f"MODE({int(custom_mode)})"


AUTOPILOTS = ("ardupilot", "px4")


@dataclass
class LinkOptions:
    """The link's settings: :class:`MavLink`'s defaults, and the config's ``mavlink.*`` keys and
    ``gimbal.enabled``, ``gimbal.component``, ``gimbal.latency_s`` (``padpose.config.SCHEMA``)."""

    autopilot: str = option("ardupilot", "LANDING_TARGET convention: ardupilot (MAV_FRAME_BODY_FRD) or px4 "
                                         "(MAV_FRAME_LOCAL_NED, absolute)", choices=AUTOPILOTS)
    source_system: int = option(1, "our MAVLink system id (usually the vehicle's)", min=1, max=255)
    source_component: int = option(191, "our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)", min=1, max=255)
    target_system: int = option(1, "the autopilot's system id (messages from others are ignored)", min=1, max=255)
    request_streams: bool = option(True, "ask the autopilot for the messages the loop needs (MAV_CMD_SET_MESSAGE_INTERVAL, "
                                         "else REQUEST_DATA_STREAM) on every link-up and restart, and warn when one "
                                         "stays below what the loop needs")
    attitude_hz: float = option(100.0, "ATTITUDE rate to ask for, Hz (the loop needs at least 50: attitude is "
                                       "interpolated at each frame's capture time)", min=1, max=400)
    link_timeout_s: float = option(3.0, "nothing from the autopilot for this long: the link is lost and reopened, s",
                                   min=0.2, max=60)
    gimbal: bool = option(False, "the camera is on a MAVLink gimbal (protocol v2): its rotation at each frame's capture "
                                 "time comes from GIMBAL_DEVICE_ATTITUDE_STATUS (asked for at 50 Hz), interpolated like "
                                 "the vehicle's attitude, instead of from `mount`; a frame without a fresh gimbal "
                                 "attitude sends nothing")
    gimbal_component: int = option(1, "component whose GIMBAL_DEVICE_ATTITUDE_STATUS is used: 1 = the autopilot "
                                      "relaying its gimbal's (stamped on the autopilot's clock), 154 = a gimbal on "
                                      "this link itself (stamped on arrival)", min=1, max=255)
    gimbal_latency_s: float = option(0.0, "the gimbal attitude describes this long before its timestamp, s (the "
                                          "gimbal's own reporting delay)", min=0, max=0.5)


_LINK = LinkOptions()


class MavLink(LinkState):
    """One autopilot link with its receive thread. Thread-safe sends."""

    def __init__(self, url: str, autopilot: str = _LINK.autopilot, source_system: int = _LINK.source_system,
                 source_component: int = _LINK.source_component, target_system: int = _LINK.target_system,
                 baud: int = 921600, signing_key: bytes | None = None, link_timeout_s: float = _LINK.link_timeout_s,
                 history_s: float = 3.0, on_event=None, request_streams: bool = _LINK.request_streams,
                 attitude_hz: float = _LINK.attitude_hz, required_streams: tuple[str, ...] | None = None,
                 gimbal: bool = _LINK.gimbal, gimbal_component: int = _LINK.gimbal_component,
                 gimbal_latency_s: float = _LINK.gimbal_latency_s):
        """``gimbal``: the camera is on a MAVLink gimbal: GIMBAL_DEVICE_ATTITUDE_STATUS from
        ``gimbal_component`` (1: the autopilot's relay) is asked for and kept (``gimbal_at``), stamped
        ``gimbal_latency_s`` earlier than its time."""
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be ardupilot or px4, not {autopilot!r}")
        self.mavutil = _mavutil()
        self.mav = self.mavutil.mavlink
        self.url = url
        self.autopilot = autopilot
        self.source_system = source_system
        self.source_component = source_component
        self.target_system = target_system
        self.baud = baud
        self.signing_key = signing_key
        self.link_timeout_s = link_timeout_s
        self.on_event = on_event
        n = int(max(100, history_s * 200))
        LinkState.__init__(self, n)
        self.clock = ClockSync()          # autopilot boot clock against the local Unix clock (TIMESYNC)
        self.rtt_s: float | None = None
        self.mode = ""
        self.armed = False
        self.connected = False
        # "attitude": ATTITUDE messages received, "bad_attitude": those (and ATTITUDE_QUATERNIONs) refused as wrong,
        # "unconfirmed_attitude": those dropped because no second sample came within 1 s to agree with them (after
        # a link-up or a gap: not known to be wrong, never used)
        self.counts = {"received": 0, "attitude": 0, "bad_attitude": 0, "unconfirmed_attitude": 0, "bad_position": 0,
                       "reconnects": 0, "sent_targets": 0, "timesync": 0, "stream_requests": 0}
        # What the loop asks the autopilot to stream, and the rates that really arrive (padpose.streams).
        if required_streams is None:
            required_streams = ("ATTITUDE", "LOCAL_POSITION_NED") if autopilot == "px4" else ("ATTITUDE",)
        if gimbal and "GIMBAL_DEVICE_ATTITUDE_STATUS" not in required_streams:
            required_streams = (*required_streams, "GIMBAL_DEVICE_ATTITUDE_STATUS")
        self.gimbal_component = int(gimbal_component)
        self.gimbal_latency_s = float(gimbal_latency_s)
        self.streams = StreamKeeper(default_needs(attitude_hz, tuple(required_streams), gimbal=gimbal),
                                    enabled=request_streams)
        self._last_att_raw: tuple | None = None  # (time, roll, pitch, yaw) of the last ATTITUDE accepted
        self._att_pending: list = []             # samples refused as a jump from it that agree with each other
        self._att_first: list = []                # (sample, rates) with nothing before them, waiting for two to agree
        self.refused_attitude: deque = deque(maxlen=64)  # (time, boot ms, values, why) of the last samples refused
        self._next_rates_event = 0.0
        self._last_boot_ms = -1
        self._await_sync = False  # the link came back after a loss with the clock synced: a round trip must confirm it
        self._last_rx = 0.0
        self._timesync_now = True
        self._conn = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._new_attitude = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="padpose-mavlink", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ connection
    def _event(self, what: str, **kw) -> None:
        if self.on_event is not None:
            try:
                self.on_event(what, **kw)
            except Exception:  # noqa: BLE001 - a logging callback must not kill the link
                pass

    def _open(self) -> None:
        url = self.url
        kwargs = dict(source_system=self.source_system, source_component=self.source_component,
                      autoreconnect=False, input=True)
        if "," in url and not url.startswith(("udp", "tcp")):
            dev, baud = url.split(",", 1)
            url, kwargs["baud"] = dev, int(baud)
        elif url.startswith("/dev/"):
            kwargs["baud"] = self.baud
        elif url.startswith("tcp:"):
            kwargs["retries"] = 0  # one try a call (this thread retries with back-off); pymavlink prints each retry
        conn = self.mavutil.mavlink_connection(url, **kwargs)
        if hasattr(conn, "handle_eof"):
            # A TCP peer that closes: an exception here (the link is lost and reopened), not pymavlink's
            # "EOF on TCP socket" printed on every read until the link times out.
            def closed(*_):
                raise ConnectionError("the autopilot closed the TCP connection")
            conn.handle_eof = closed
            conn.handle_disconnect = closed
        if isinstance(conn, self.mavutil.mavudp):
            self._datagram_bound(conn)
        if self.signing_key is not None:
            conn.setup_signing(self.signing_key, sign_outgoing=True)
        self._conn = conn
        self._last_rx = time.monotonic()

    def _datagram_bound(self, conn) -> None:
        """A UDP datagram carries whole MAVLink packets: bytes of an unfinished packet left from one datagram
        (garbage holding a start byte, or a cut datagram) are dropped when the next arrives, instead of letting
        pymavlink's parser take the next datagram's good packets as the rest of that one."""
        recv, mav = conn.recv, conn.mav

        def recv_datagram(n=None):
            data = recv(n)
            if data:
                rest = mav.buf[mav.buf_index:]
                if rest and rest[0] in (0xFD, 0xFE):
                    if len(rest) < 3:
                        need = 1 << 30
                    elif rest[0] == 0xFD:  # MAVLink 2: 10-byte header, CRC, 13-byte signature when flagged
                        need = rest[1] + 12 + (13 if rest[2] & 0x01 else 0)
                    else:                  # MAVLink 1: 6-byte header and CRC
                        need = rest[1] + 8
                    if len(rest) < need:
                        mav.buf, mav.buf_index, mav.expected_length = bytearray(), 0, 8
                        self.counts["cut_packets"] = self.counts.get("cut_packets", 0) + 1
            return data

        conn.recv = recv_datagram

    def _close(self) -> None:
        c, self._conn = self._conn, None
        if c is not None:
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass

    def _mark_lost(self, why: str) -> None:
        if self.connected:
            self.connected = False
            self._event("link lost", reason=why)
        self._close()

    def _run(self) -> None:
        next_hb = 0.0
        next_ts = 0.0
        backoff = 0.1
        while not self._stop.is_set():
            if self._conn is None:
                try:
                    self._open()
                    backoff = 0.1
                except Exception as exc:  # noqa: BLE001 - serial/socket errors of every kind
                    self._event("connect failed", reason=str(exc))
                    self._stop.wait(backoff)
                    backoff = min(0.25, backoff * 2)
                    continue
            now = time.monotonic()
            try:
                if now >= next_hb:
                    self._send_heartbeat()
                    next_hb = now + 1.0
                if now >= next_ts or self._timesync_now:
                    self._timesync_now = False
                    self._send_timesync_request()
                    next_ts = now + (0.1 if len(self.clock.samples) < 8 else 0.5)
                if self.connected:
                    self._keep_streams(now)
                msg = self._conn.recv_match(blocking=True, timeout=0.05)
            except Exception as exc:  # noqa: BLE001
                self._mark_lost(f"{type(exc).__name__}: {exc}")
                self._stop.wait(backoff)
                continue
            if msg is None:
                if time.monotonic() - self._last_rx > self.link_timeout_s:
                    was = self.connected
                    self._mark_lost(f"nothing received for {self.link_timeout_s:g} s")
                    if not was:
                        self._stop.wait(backoff)
                        backoff = min(0.25, backoff * 2)
                continue
            try:
                self._handle(msg)
            except Exception as exc:  # noqa: BLE001 - one message must never stop the link's thread
                self.counts["handler_errors"] = self.counts.get("handler_errors", 0) + 1
                if self.counts["handler_errors"] <= 3:
                    self._event("message not handled", message=msg.get_type(), reason=f"{type(exc).__name__}: {exc}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._close()

    # ------------------------------------------------------------------ receive
    def _handle(self, msg) -> None:
        t_rx = time.time()
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        if msg.get_srcSystem() != self.target_system:
            return
        self._last_rx = time.monotonic()
        self.counts["received"] += 1
        if not self.connected:
            self.connected = True
            if self.counts["received"] > 1:
                self.counts["reconnects"] += 1
            # An autopilot that answered TIMESYNC before will again: until it has, its clock is unconfirmed.
            self._await_sync = self.clock.synced
            self._timesync_now = True
            self.streams.restart("link up")
            self._next_rates_event = time.monotonic() + 3.0
            self._event("link up", reconnects=self.counts["reconnects"])
        self.streams.on_message(mtype)
        if mtype == "HEARTBEAT":
            if msg.type in (self.mav.MAV_TYPE_GCS, self.mav.MAV_TYPE_ONBOARD_CONTROLLER):
                return
            name = flight_mode_name(msg.autopilot, msg.type, msg.base_mode, msg.custom_mode)
            if name.startswith("MODE("):  # not in our tables (a plane, a rover): pymavlink's name, if it has one
                try:
                    name = self.mavutil.mode_string_v10(msg) or name
                except Exception:  # noqa: BLE001
                    pass
            if name != self.mode:
                self._mode_changed(t_rx, name)
            self.mode = name
            self.armed = bool(msg.base_mode & self.mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif mtype == "TIMESYNC":
            self._handle_timesync(msg, t_rx)
        elif mtype == "COMMAND_ACK":
            self.streams.on_ack(msg.command, msg.result)
        elif mtype == "SYSTEM_TIME":
            self._check_reboot(msg.time_boot_ms)
        elif mtype == "ATTITUDE":
            self.counts["attitude"] += 1
            self._add_attitude(msg.time_boot_ms, t_rx, (msg.roll, msg.pitch, msg.yaw),
                               (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
        elif mtype == "ATTITUDE_QUATERNION":
            q = (msg.q1, msg.q2, msg.q3, msg.q4)
            n = math.sqrt(sum(x * x for x in q)) if all(math.isfinite(x) for x in q) else float("nan")
            if not abs(n - 1.0) < 0.01:  # not a rotation: never turned into angles
                self._refuse_attitude(t_rx, msg.time_boot_ms, q, "not a rotation")
                return
            self._add_attitude(msg.time_boot_ms, t_rx, quat_to_euler(*q),
                               (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
        elif mtype == "LOCAL_POSITION_NED":
            self._check_reboot(msg.time_boot_ms)
            t = self._local_time(msg.time_boot_ms, t_rx)
            v = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if all(math.isfinite(x) and abs(x) < MAX_LOCAL_M for x in v):
                self.local_pos.add(t, v)
            else:
                self.counts["bad_position"] += 1
        elif mtype == "GLOBAL_POSITION_INT":
            self._check_reboot(msg.time_boot_ms)
            t = self._local_time(msg.time_boot_ms, t_rx)
            lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
            if -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0:
                self.global_pos.add(t, (lat, lon, msg.alt * 1e-3, msg.relative_alt * 1e-3))
            else:
                self.counts["bad_position"] += 1
        elif mtype == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            self._add_gimbal(msg, t_rx)
        elif mtype == "DISTANCE_SENSOR":
            if msg.min_distance <= msg.current_distance <= msg.max_distance:
                self.distance.add(self._local_time(msg.time_boot_ms, t_rx), (msg.current_distance * 0.01,))

    def _add_gimbal(self, msg, t_rx: float) -> None:
        """The camera gimbal's attitude: the autopilot's relay (its boot clock) of the gimbal's report, or the
        gimbal's own message (another component: its clock is its own, so the receive time stamps it)."""
        if msg.get_srcComponent() != self.gimbal_component:
            return
        q = list(msg.q)
        if not quat_ok(q):
            self.counts["bad_gimbal"] = self.counts.get("bad_gimbal", 0) + 1
            return
        if msg.get_srcComponent() == 1:
            self._check_reboot(msg.time_boot_ms)
            t = self._local_time(msg.time_boot_ms, t_rx)
        else:
            t = t_rx
        self.add_gimbal(t - self.gimbal_latency_s, q, bool(msg.flags & FLAG_YAW_IN_EARTH_FRAME))

    def _check_reboot(self, boot_ms: int) -> None:
        if self._last_boot_ms >= 0 and boot_ms + 1000 < self._last_boot_ms:
            # The autopilot restarted: its clock began again, the histories and the offset are void.
            for h in (self.attitude, self.local_pos, self.global_pos, self.distance, self.gimbal):
                h.clear()
            self.clock.clear()
            self._timesync_now = True
            self._last_att_raw = None
            self._att_first = []
            self.streams.restart("autopilot restarted")
            self._event("autopilot clock restarted")
        self._last_boot_ms = boot_ms

    @property
    def clock_confirmed(self) -> bool:
        """False from a reconnection (the link was lost and is back, with the clock synced before) until the
        first TIMESYNC round trip on it: that either confirms the autopilot's clock or, when it restarted, starts
        the clock and the histories again. The flight loop sends nothing while it is False."""
        return not self._await_sync

    @property
    def offset_s(self) -> float | None:
        """Autopilot boot time - local Unix time, now (None before the first TIMESYNC round trip)."""
        return self.clock.offset_at(time.time())

    @property
    def offset_bound_s(self) -> float | None:
        """The most ``offset_s`` can be off now, s, from the TIMESYNC round trips (None before the first)."""
        return self.clock.bound_at(time.time())

    def _local_time(self, boot_ms: int, t_rx: float) -> float:
        off = self.clock.offset_at(t_rx)
        if off is None:
            return t_rx
        return boot_ms * 1e-3 - off

    def _refuse_attitude(self, t, boot_ms, values, why: str, counter: str = "bad_attitude") -> None:
        self.counts[counter] += 1
        self.refused_attitude.append((t, boot_ms, tuple(float(x) for x in values), why))

    def _add_attitude(self, boot_ms: int, t_rx: float, rpy, body_rates=None) -> None:
        """One attitude sample (roll, pitch, yaw rad) and its body rates (p, q, r rad/s; the interpolation
        across a stall uses them)."""
        self._check_reboot(boot_ms)
        t = self._local_time(boot_ms, t_rx)
        self.attitude_heard_t = t
        sample = (t, *rpy)
        if not attitude_sample_ok(rpy):  # not an angle at all
            self._refuse_attitude(t, boot_ms, rpy, "not an angle")
            return
        prev = self._last_att_raw
        if prev is not None and t - prev[0] > 1.0:
            prev = None  # after a gap in the stream, nothing to compare the rate with
        if prev is None:
            # Nothing to judge this sample by (link-up, a restart, a long gap): the history starts at the first
            # two samples that agree with each other, so that a one-sample spike never starts it. Those waiting
            # that the pair disagrees with are refused.
            # (one received out of order, stamped before those waiting, is judged with them: a datagram may
            # overtake another)
            waiting = [w for w in self._att_first if t - w[0][0] <= 1.0]
            for w in self._att_first:
                if w not in waiting:
                    self._refuse_attitude(w[0][0], None, w[0][1:], "no sample agreed with it within 1 s",
                                          "unconfirmed_attitude")
            match = next((w for w in reversed(waiting) if _agree(w[0], sample)), None)
            if match is None:
                self._att_first = (waiting + [(sample, body_rates)])[-3:]
                for w in waiting[:-2]:
                    self._refuse_attitude(w[0][0], None, w[0][1:], "no sample agreed with it")
                return
            for w in waiting:
                if w is match or _agree(w[0], match[0]):
                    self.add_attitude(w[0][0], w[0][1:], w[1])
                else:
                    self._refuse_attitude(w[0][0], None, w[0][1:], "a jump from the samples that agree")
            self._att_first = []
        elif not attitude_sample_ok(rpy, prev, t):
            # A jump from the last accepted sample: refused, unless it is the autopilot's estimate itself that
            # moved (an EKF reset): three samples in a row that agree with each other start a new history
            # (never interpolated across the jump).
            self._refuse_attitude(t, boot_ms, rpy, "a jump from the last sample")
            pend = self._att_pending
            if pend and attitude_sample_ok(rpy, pend[-1][0], t):
                pend.append((sample, body_rates))
            else:
                self._att_pending = pend = [(sample, body_rates)]
            if len(pend) < 3:
                return
            self.attitude.clear()
            for s, w in pend[:-1]:
                self.add_attitude(s[0], s[1:], w)
            self._att_pending = []
            self._event("attitude jumped", text="the autopilot's attitude jumped (an estimator reset?): "
                        "the attitude history starts again")
        self._att_pending = []
        self._last_att_raw = sample
        self.add_attitude(t, rpy, body_rates)
        with self._new_attitude:
            self._new_attitude.notify_all()

    def _handle_timesync(self, msg, t_rx: float) -> None:
        now_ns = int(t_rx * 1e9)
        if msg.tc1 == 0:
            # A request from the autopilot: answer with our clock.
            with self._send_lock:
                if self._conn is not None:
                    self._conn.mav.timesync_send(now_ns, msg.ts1)
            return
        # A reply to our request: ts1 is our send time, tc1 the autopilot's time (ns).
        rtt = (now_ns - msg.ts1) * 1e-9
        if not (0 <= rtt < 1.0):
            return
        t_mid = 0.5 * (msg.ts1 + now_ns) * 1e-9
        offset = msg.tc1 * 1e-9 - t_mid
        self.counts["timesync"] += 1
        first = not self.clock.synced
        if self.clock.add(t_mid, rtt, offset):
            # The autopilot's clock jumped: it restarted (its boot clock began again) or was reset.
            self._event("timesync offset jumped", offset_s=offset)
            self._last_att_raw = None
            self._att_first = []
            self.streams.restart("autopilot clock jumped")
            first = True
        if first:
            # Samples stamped on the receive clock, or on the clock before the jump, sit on another clock: the
            # histories, and the ATTITUDE samples kept to judge the next ones by, start again on this one.
            for h in (self.attitude, self.local_pos, self.global_pos, self.distance, self.gimbal):
                h.clear()
            self._last_att_raw = None
            self._att_first = []
            self._att_pending = []
        self._await_sync = False
        self.rtt_s = rtt

    # ------------------------------------------------------------------ send
    def _send_heartbeat(self) -> None:
        with self._send_lock:
            self._conn.mav.heartbeat_send(self.mav.MAV_TYPE_ONBOARD_CONTROLLER, self.mav.MAV_AUTOPILOT_INVALID,
                                          0, 0, self.mav.MAV_STATE_ACTIVE)

    def _send_timesync_request(self) -> None:
        with self._send_lock:
            self._conn.mav.timesync_send(0, int(time.time() * 1e9))

    def _keep_streams(self, now: float) -> None:
        """Sends the stream requests that are due, warns once about a needed stream that stays low, and
        logs the measured rates 3 s after each link-up and every 30 s."""
        for act in self.streams.due():
            with self._send_lock:
                if act[0] == "interval":
                    need = act[1]
                    self._conn.mav.command_long_send(self.target_system, 1, self.mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                     0, need.msg_id, int(round(1e6 / need.ask_hz)), 0, 0, 0, 0, 0)
                else:
                    _, group, hz = act
                    self._conn.mav.request_data_stream_send(self.target_system, 1, group, int(round(hz)), 1)
            self.counts["stream_requests"] += 1
        warn, recovered = self.streams.new_warnings()
        for need, hz in warn:
            self._event("stream low", message=need.name, hz=round(hz, 1), need_hz=need.need_hz,
                        text=warning_text(need, hz))
        for need, hz in recovered:
            self._event("stream recovered", message=need.name, hz=round(hz, 1), need_hz=need.need_hz,
                        text=f"{need.name} now arrives at {hz:.0f} Hz (the loop needs {need.need_hz:g} Hz)")
        if now >= self._next_rates_event:
            self._next_rates_event = now + 30.0
            self._event("stream rates", **self.streams.summary())

    def send_target_relative(self, fields: dict) -> bool:
        """Sends one TARGET_RELATIVE (fields from :func:`padpose.targets.target_relative_fields`); False with no link."""
        with self._send_lock:
            if self._conn is None or not self.connected:
                return False
            try:
                self._conn.mav.send(target_relative_class(self.mav)(**fields))
            except Exception as exc:  # noqa: BLE001
                self._event("send failed", reason=str(exc))
                return False
        self.counts["sent_target_relative"] = self.counts.get("sent_target_relative", 0) + 1
        return True

    def send_gimbal_pitchyaw(self, pitch_deg: float, yaw_deg: float) -> bool:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW to the autopilot (the gimbal manager): pitch against the horizon
        and yaw relative to the nose, degrees, every gimbal; False with no link."""
        nan = float("nan")
        with self._send_lock:
            if self._conn is None or not self.connected:
                return False
            try:
                self._conn.mav.command_long_send(self.target_system, 1, MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0,
                                                 float(pitch_deg), float(yaw_deg), nan, nan, 0, 0, 0)
            except Exception as exc:  # noqa: BLE001
                self._event("send failed", reason=str(exc))
                return False
        self.counts["gimbal_commands"] = self.counts.get("gimbal_commands", 0) + 1
        return True

    def stream_rates(self, window_s: float = 1.0) -> dict[str, float]:
        """Messages per second received over the last ``window_s`` seconds, for each message the loop asks for."""
        return self.streams.rates(window_s)

    def send_landing_target(self, fields: dict) -> bool:
        """Sends one LANDING_TARGET (fields from :func:`padpose.targets.landing_target_fields`); False with no link."""
        with self._send_lock:
            if self._conn is None or not self.connected:
                return False
            try:
                self._conn.mav.landing_target_send(**fields)
            except Exception as exc:  # noqa: BLE001
                self._event("send failed", reason=str(exc))
                return False
        self.counts["sent_targets"] += 1
        return True

    # ------------------------------------------------------------------ queries
    def to_autopilot_us(self, t_local: float) -> int | None:
        """A local Unix time as the autopilot's boot time in microseconds (None before TIMESYNC)."""
        return self.to_autopilot(t_local)[0]

    def to_autopilot(self, t_local: float) -> tuple[int | None, float | None]:
        """(the autopilot's boot time in microseconds at local time t_local, the most it can be off in
        seconds: :meth:`padpose.clocksync.ClockSync.bound_at`), both from one TIMESYNC fit; (None, None)
        before the first round trip."""
        off, bound = self.clock.map(t_local)
        if off is None:
            return None, None
        return max(0, int(round((t_local + off) * 1e6))), bound

    def attitude_at(self, t: float, wait_s: float = 0.0, max_hold_s: float = 0.1) -> AttitudeSample | None:
        """Attitude interpolated at local time t; waits up to wait_s for a sample after t."""
        if wait_s > 0:
            deadline = time.monotonic() + wait_s
            with self._new_attitude:
                while True:
                    last_t, _ = self.attitude.latest()
                    if last_t is not None and last_t >= t:
                        break
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._new_attitude.wait(left)
        v = self.attitude.at(t, max_hold_s=max_hold_s)
        return None if v is None else AttitudeSample(float(v[0]), float(v[1]), float(v[2]))


# ----------------------------------------------------------------------------- TARGET_RELATIVE (PX4's VTE)
# The development dialect's TARGET_RELATIVE (id 511): the pad's position relative to the sensor, its
# uncertainty and the sensor's attitude, for PX4's Vision Target Estimator. pymavlink's bundled development
# dialect predates it, so the message is built here from its definition (fields in wire order: uint64
# timestamp, float x y z, float pos_std[3], float yaw_std, float q_target[4], float q_sensor[4], uint8 id,
# frame, type; CRC_EXTRA 28, 71 bytes). tests/test_target_relative.py decodes it with a dialect that
# pymavlink's own generator (mavgen) builds from the XML definition.
TARGET_RELATIVE_ID = 511
TARGET_RELATIVE_CRC_EXTRA = 28

_TR_CLASSES: dict = {}


def target_relative_class(mavlink_module):
    """The TARGET_RELATIVE message class for a pymavlink dialect module (built once per module)."""
    cls = _TR_CLASSES.get(id(mavlink_module))
    if cls is not None:
        return cls
    import struct

    base = mavlink_module.MAVLink_message

    class MAVLink_target_relative_message(base):  # noqa: N801 - pymavlink's naming
        id = TARGET_RELATIVE_ID
        msgname = "TARGET_RELATIVE"
        fieldnames = ["timestamp", "id", "frame", "x", "y", "z", "pos_std", "yaw_std", "q_target", "q_sensor", "type"]
        ordered_fieldnames = ["timestamp", "x", "y", "z", "pos_std", "yaw_std", "q_target", "q_sensor", "id", "frame", "type"]
        fieldtypes = ["uint64_t", "uint8_t", "uint8_t", "float", "float", "float", "float", "float", "float", "float", "uint8_t"]
        fielddisplays_by_name: dict = {}
        fieldenums_by_name = {"frame": "TARGET_OBS_FRAME", "type": "LANDING_TARGET_TYPE"}
        fieldunits_by_name = {"timestamp": "us", "x": "m", "y": "m", "z": "m", "pos_std": "m", "yaw_std": "rad"}
        native_format = bytearray(b"<QfffffffBBB")
        orders = [0, 8, 9, 1, 2, 3, 4, 5, 6, 7, 10]
        lengths = [1, 1, 1, 1, 3, 1, 4, 4, 1, 1, 1]
        array_lengths = [0, 0, 0, 0, 3, 0, 4, 4, 0, 0, 0]
        crc_extra = TARGET_RELATIVE_CRC_EXTRA
        unpacker = struct.Struct("<Qfff3ff4f4fBBB")
        instance_field = None
        instance_offset = -1

        def __init__(self, timestamp, id, frame, x, y, z, pos_std, yaw_std, q_target, q_sensor, type):  # noqa: A002
            base.__init__(self, TARGET_RELATIVE_ID, "TARGET_RELATIVE")
            self._fieldnames = self.fieldnames
            self._instance_field = None
            self._instance_offset = -1
            self.timestamp, self.id, self.frame, self.type = int(timestamp), int(id), int(frame), int(type)
            self.x, self.y, self.z = float(x), float(y), float(z)
            self.pos_std = [float(v) for v in pos_std]
            self.yaw_std = float(yaw_std)
            self.q_target = [float(v) for v in q_target]
            self.q_sensor = [float(v) for v in q_sensor]

        def pack(self, mav, force_mavlink1=False):
            return self._pack(mav, self.crc_extra, self.unpacker.pack(
                self.timestamp, self.x, self.y, self.z, *self.pos_std, self.yaw_std, *self.q_target, *self.q_sensor,
                self.id, self.frame, self.type), force_mavlink1=force_mavlink1)

    _TR_CLASSES[id(mavlink_module)] = MAVLink_target_relative_message
    return MAVLink_target_relative_message
