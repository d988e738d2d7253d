"""What the flight loop asks the autopilot to stream, and how fast it really arrives.

An autopilot's companion port does not stream what a vision loop needs by default (ArduPilot's
``MAVn_*`` stream rates are zero on most ports; PX4's rates depend on the port's mode). So on every
link-up and after an autopilot restart the loop asks for each message it uses with
MAV_CMD_SET_MESSAGE_INTERVAL (MAVLink's message-interval protocol, supported by ArduPilot and PX4), and
with the older REQUEST_DATA_STREAM when the autopilot does not accept that command. It then measures the
rate each message actually arrives at, asks again (with back-off) while a needed one stays below what the
loop needs, and warns once per link-up for each one that stays low.

:class:`StreamKeeper` holds that logic with an injected clock and no I/O: :class:`padpose.mavlink.MavLink`
feeds it received message names, ACKs and link events, and sends what :meth:`StreamKeeper.due` returns.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_ACCEPTED = 0
# REQUEST_DATA_STREAM groups (MAV_DATA_STREAM): where ArduPilot puts each message.
MAV_DATA_STREAM_POSITION = 6
MAV_DATA_STREAM_EXTRA1 = 10
MAV_DATA_STREAM_EXTRA3 = 12


@dataclass(frozen=True)
class StreamNeed:
    """One message the loop asks for."""

    name: str            #: MAVLink message name
    msg_id: int          #: its id (the first parameter of MAV_CMD_SET_MESSAGE_INTERVAL)
    ask_hz: float        #: rate asked for
    need_hz: float       #: the rate the loop wants (0: used when present; never asked again)
    data_stream: int     #: REQUEST_DATA_STREAM group that carries it (the fallback)
    why: str             #: what the loop uses it for (the warning says it)
    required: bool = False  #: this configuration cannot work without it: warned about when it stays low


def default_needs(attitude_hz: float = 100.0, required: tuple[str, ...] = ("ATTITUDE",),
                  gimbal: bool = False) -> tuple[StreamNeed, ...]:
    """What the flight loop asks for: attitude to interpolate at each frame's capture time (at least 50 Hz:
    a frame is never more than 10 ms from a sample), positions for PX4's absolute target and for GPS
    activation, the rangefinder and the autopilot's clock when present. ``required``: the names this
    configuration cannot fly without (the flight loop adds LOCAL_POSITION_NED for PX4 and
    GLOBAL_POSITION_INT for GPS activation). ``gimbal``: the camera's gimbal attitude too (50 Hz asked,
    25 needed: the camera's rotation at each capture time)."""
    needs = (
        StreamNeed("ATTITUDE", 30, float(attitude_hz), 50.0, MAV_DATA_STREAM_EXTRA1,
                   "roll and pitch at each frame's capture time (the pose prior and the target's rotation)"),
        StreamNeed("LOCAL_POSITION_NED", 32, 20.0, 10.0, MAV_DATA_STREAM_POSITION,
                   "the vehicle's position at capture time (PX4's absolute LANDING_TARGET)"),
        StreamNeed("GLOBAL_POSITION_INT", 33, 20.0, 10.0, MAV_DATA_STREAM_POSITION,
                   "GPS activation near the landing point"),
        StreamNeed("DISTANCE_SENSOR", 132, 20.0, 0.0, MAV_DATA_STREAM_EXTRA3, "the rangefinder, when fitted"),
        StreamNeed("SYSTEM_TIME", 2, 2.0, 0.0, MAV_DATA_STREAM_EXTRA3, "the autopilot's clock"),
    )
    if gimbal:
        needs = needs + (StreamNeed("GIMBAL_DEVICE_ATTITUDE_STATUS", 285, 50.0, 25.0, MAV_DATA_STREAM_EXTRA3,
                                    "the camera gimbal's attitude at each frame's capture time"),)
    unknown = set(required) - {n.name for n in needs}
    if unknown:
        raise ValueError(f"unknown stream(s) {sorted(unknown)}: known {[n.name for n in needs]}")
    return tuple(StreamNeed(n.name, n.msg_id, n.ask_hz, n.need_hz, n.data_stream, n.why, n.name in required)
                 for n in needs)


LOW_FRACTION = 0.9   # a measured rate below this fraction of the need is "low" (timing jitter aside)
WINDOW_S = 1.0       # rates are counted over the last second
RETRY_S = 0.5        # a stream still below its rate this long after a request is asked for again, ...
RETRY_FAST_S = 3.0   # ... every RETRY_S for the first 3 s of a link-up (an autopilot that has just booted ignores
                     # the first requests for about a second), then after 1, 2, 4, 8 s
MAX_RETRY_S = 8.0    # the longest wait between repeated requests while a needed stream stays low
FALLBACK_S = 1.0     # no ACK of SET_MESSAGE_INTERVAL this long after asking: REQUEST_DATA_STREAM too
WARN_S = 3.0         # a needed stream still low this long after link-up is warned about (once a link-up)


@dataclass
class _Epoch:
    """One link-up (or autopilot boot): requests and warnings start afresh."""

    t0: float
    reason: str
    next_request: float
    retry_s: float = RETRY_S
    requests: int = 0
    acked: bool = False
    refused: bool = False
    fallback_sent: bool = False
    warned: set = field(default_factory=set)
    recovered: set = field(default_factory=set)
    reached_s: dict = field(default_factory=dict)   # message -> seconds after t0 its need was first met


class StreamKeeper:
    """Stream requests and measured rates for one link (see the module docstring). Thread-safe enough
    for one receive thread calling everything; ``rates()`` may be read from another thread."""

    def __init__(self, needs: tuple[StreamNeed, ...] | None = None, clock=time.monotonic, enabled: bool = True):
        self.needs = tuple(needs if needs is not None else default_needs())
        self.clock = clock
        self.enabled = enabled
        self._by_name = {n.name: n for n in self.needs}
        self._seen: dict[str, deque] = {n.name: deque(maxlen=2000) for n in self.needs}
        self.epoch: _Epoch | None = None
        self.history: list[dict] = []   # one summary per finished epoch (reasons, requests, reached_s)

    # ------------------------------------------------------------------ events in
    def restart(self, reason: str) -> None:
        """A link-up or an autopilot restart: ask for everything at once."""
        now = self.clock()
        if self.epoch is not None:
            self.history.append(self.summary())
        self.epoch = _Epoch(t0=now, reason=reason, next_request=now)

    def on_message(self, name: str) -> None:
        q = self._seen.get(name)
        if q is None:
            return
        now = self.clock()
        q.append(now)
        e = self.epoch
        if e is not None and name not in e.reached_s:
            need = self._by_name[name].need_hz
            if need > 0 and self._rate(q, now) >= LOW_FRACTION * need:
                e.reached_s[name] = round(now - e.t0, 3)

    def on_ack(self, command: int, result: int) -> None:
        if command != MAV_CMD_SET_MESSAGE_INTERVAL or self.epoch is None:
            return
        if result == MAV_RESULT_ACCEPTED:
            self.epoch.acked = True
        else:
            self.epoch.refused = True

    # ------------------------------------------------------------------ what to send
    def due(self) -> list[tuple]:
        """Requests to send now: ``("interval", StreamNeed)`` for MAV_CMD_SET_MESSAGE_INTERVAL,
        ``("data_stream", group, hz)`` for REQUEST_DATA_STREAM. Empty most of the time."""
        e = self.epoch
        if not self.enabled or e is None:
            return []
        now = self.clock()
        out: list[tuple] = []
        first = e.requests == 0
        if now >= e.next_request:
            todo = self.needs if first else self.low(now)
            out += [("interval", n) for n in todo]
            if todo:
                e.requests += 1
                if not first and now - e.t0 >= RETRY_FAST_S:
                    e.retry_s = min(MAX_RETRY_S, e.retry_s * 2)
            e.next_request = now + e.retry_s
        # The older protocol where the command is refused or never answered, while a required stream is low.
        if not e.fallback_sent and (e.refused or (not e.acked and now - e.t0 >= FALLBACK_S)) \
                and self.low(now, required_only=True):
            groups: dict[int, float] = {}
            for n in self.needs:
                groups[n.data_stream] = max(groups.get(n.data_stream, 0.0), min(n.ask_hz, 50.0))
            out += [("data_stream", g, hz) for g, hz in sorted(groups.items())]
            e.fallback_sent = True
        return out

    # ------------------------------------------------------------------ measures
    @staticmethod
    def _rate(q: deque, now: float, window_s: float = WINDOW_S) -> float:
        n = 0
        for t in reversed(q):
            if t <= now - window_s:
                break
            n += 1
        return n / window_s

    def rates(self, window_s: float = WINDOW_S) -> dict[str, float]:
        """Messages per second over the last ``window_s`` seconds, for every message asked for."""
        now = self.clock()
        return {name: self._rate(q, now, window_s) for name, q in self._seen.items()}

    def low(self, now: float | None = None, required_only: bool = False) -> list[StreamNeed]:
        """Streams with a rate to meet measured below ``LOW_FRACTION`` of it."""
        now = self.clock() if now is None else now
        return [n for n in self.needs if n.need_hz > 0 and (n.required or not required_only)
                and self._rate(self._seen[n.name], now) < LOW_FRACTION * n.need_hz]

    def new_warnings(self) -> tuple[list[tuple[StreamNeed, float]], list[tuple[StreamNeed, float]]]:
        """(warnings, recoveries): (need, measured Hz) for each required stream still low ``WARN_S`` after
        this epoch began, once per epoch; and for each warned one that has since reached its rate."""
        e = self.epoch
        if not self.enabled or e is None or e.requests == 0:
            return [], []
        now = self.clock()
        if now - e.t0 < WARN_S:
            return [], []
        low = {n.name for n in self.low(now, required_only=True)}
        warn, ok = [], []
        for n in self.needs:
            if n.name in low and n.name not in e.warned:
                e.warned.add(n.name)
                warn.append((n, self._rate(self._seen[n.name], now)))
            elif n.name in e.warned and n.name not in low and n.name not in e.recovered:
                e.recovered.add(n.name)
                ok.append((n, self._rate(self._seen[n.name], now)))
        return warn, ok

    def summary(self) -> dict:
        """This epoch's requests and how long each needed stream took to reach its need."""
        e = self.epoch
        rates = {k: round(v, 1) for k, v in self.rates().items()}
        if e is None:
            return {"rates_hz": rates}
        return {"reason": e.reason, "requests": e.requests, "acked": e.acked, "refused": e.refused,
                "fallback": e.fallback_sent, "reached_s": dict(e.reached_s), "rates_hz": rates,
                "low": sorted(e.warned)}


def warning_text(need: StreamNeed, hz: float) -> str:
    return (f"{need.name} arrives at {hz:.0f} Hz, the loop needs {need.need_hz:g} Hz for {need.why}; "
            f"asked for {need.ask_hz:g} Hz and the autopilot did not raise it: check the port's stream-rate "
            f"parameters (ArduPilot MAVn_*/SRn_*, PX4 MAV_n_MODE/MAV_n_RATE) or the link's bandwidth")


__all__ = ["StreamNeed", "StreamKeeper", "default_needs", "warning_text", "MAV_CMD_SET_MESSAGE_INTERVAL"]
