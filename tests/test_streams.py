"""Stream requests and measured rates (padpose.streams), and the attitude check on arrival
(padpose.mavlink.attitude_sample_ok): a fake clock, no sockets."""
from __future__ import annotations

import math

import pytest

from padpose.mavlink import attitude_sample_ok
from padpose.streams import MAV_CMD_SET_MESSAGE_INTERVAL, StreamKeeper, default_needs


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def feed(keeper, clock, name, hz, seconds):
    n = int(round(hz * seconds))
    for _ in range(n):
        clock.t += 1.0 / hz
        keeper.on_message(name)


def test_link_up_asks_for_every_stream_at_once_with_its_interval():
    clock = Clock()
    k = StreamKeeper(default_needs(100.0), clock=clock)
    assert k.due() == []  # no link yet
    k.restart("link up")
    acts = k.due()
    asked = {a[1].name: a[1] for a in acts if a[0] == "interval"}
    assert set(asked) == {"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "DISTANCE_SENSOR", "SYSTEM_TIME"}
    assert asked["ATTITUDE"].msg_id == 30 and asked["ATTITUDE"].ask_hz == 100.0
    assert int(round(1e6 / asked["ATTITUDE"].ask_hz)) == 10000  # the interval in microseconds
    assert asked["LOCAL_POSITION_NED"].ask_hz >= 10 and asked["GLOBAL_POSITION_INT"].ask_hz >= 10
    assert k.due() == []  # nothing more until the retry time


def test_low_streams_are_asked_again_with_back_off_and_warned_once():
    clock = Clock()
    k = StreamKeeper(default_needs(100.0, required=("ATTITUDE",)), clock=clock)
    k.restart("link up")
    k.due()
    k.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0)
    times = []
    for _ in range(200):  # 20 s with nothing arriving
        clock.t += 0.1
        acts = k.due()
        if acts:
            times.append(round(clock.t - 100.0, 1))
            # only the streams with a rate to meet are asked again
            assert {a[1].name for a in acts} == {"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"}
    gaps = [b - a for a, b in zip([0.0] + times, times)]
    # every 0.5 s for the first 3 s of the link-up, then backing off
    assert gaps[:9] == pytest.approx([0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 2.0, 4.0], abs=0.11)
    assert max(gaps) <= 8.0 + 0.11
    warn, ok = k.new_warnings()
    assert [w[0].name for w in warn] == ["ATTITUDE"] and warn[0][1] == 0.0  # required only, once
    assert k.new_warnings() == ([], [])
    feed(k, clock, "ATTITUDE", 100, 1.5)
    warn, ok = k.new_warnings()
    assert warn == [] and [o[0].name for o in ok] == ["ATTITUDE"]


def test_rates_and_time_to_reach_them():
    clock = Clock()
    k = StreamKeeper(default_needs(100.0), clock=clock)
    k.restart("link up")
    k.due()
    clock.t += 0.3
    feed(k, clock, "ATTITUDE", 100, 2.0)
    assert k.rates()["ATTITUDE"] == pytest.approx(100, abs=1)
    assert k.summary()["reached_s"]["ATTITUDE"] == pytest.approx(0.3 + 0.9 * 50 / 100, abs=0.02)
    clock.t += 1.5  # the stream stops (an autopilot restart)
    assert k.rates()["ATTITUDE"] == 0.0
    k.restart("autopilot restarted")
    assert len([a for a in k.due() if a[0] == "interval"]) == 5
    assert k.history[0]["reason"] == "link up"


def test_request_data_stream_where_the_command_is_refused_or_unanswered():
    for refuse in (True, False):
        clock = Clock()
        k = StreamKeeper(default_needs(100.0), clock=clock)
        k.restart("link up")
        k.due()
        if refuse:
            k.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 3)  # MAV_RESULT_UNSUPPORTED
        else:
            clock.t += 1.05
        groups = {a[1]: a[2] for a in k.due() if a[0] == "data_stream"}
        assert groups[10] == 50 and groups[6] == 20 and 12 in groups  # EXTRA1 (ATTITUDE), POSITION, EXTRA3
        clock.t += 5
        assert not [a for a in k.due() if a[0] == "data_stream"]  # once per link-up


def test_accepted_command_needs_no_fallback_and_met_rates_no_retry():
    clock = Clock()
    k = StreamKeeper(default_needs(100.0), clock=clock)
    k.restart("link up")
    k.due()
    k.on_ack(MAV_CMD_SET_MESSAGE_INTERVAL, 0)
    for _ in range(40):
        for name, hz in (("ATTITUDE", 100), ("LOCAL_POSITION_NED", 20), ("GLOBAL_POSITION_INT", 20)):
            for _ in range(hz // 10):
                k.on_message(name)
        clock.t += 0.1
        assert k.due() == []
    assert k.new_warnings() == ([], [])


def test_attitude_sample_check():
    ok = attitude_sample_ok
    assert ok((0.1, -0.2, 3.0))
    assert ok((0.1, -0.2, 6.0))               # yaw in [0, 2 pi)
    assert not ok((0.1, -0.2, 1e30))          # huge but finite: refused, never wrapped
    assert not ok((0.1, -0.2, 1e20))
    assert not ok((float("nan"), 0.0, 0.0))
    assert not ok((0.0, 0.0, float("inf")))
    assert not ok((0.0, 1.7, 0.0))            # pitch beyond +-90 deg
    assert not ok((7.0, 0.0, 0.0))
    prev = (10.0, 0.0, 0.0, 3.1)
    assert ok((0.05, 0.0, -3.1), prev, 10.01)  # across +-pi: 0.08 rad in 10 ms
    assert not ok((0.0, 0.0, 1.0), prev, 10.01)  # 2.1 rad of yaw in 10 ms
    assert not ok((0.0, 0.0, 1.0), prev, 11.0)   # the same change after a second's gap: one sample cannot show it
    assert not ok((0.0, 1.5, 3.1), prev, 10.05)  # a 90 deg spike after a 50 ms stall (2000 deg/s would allow it)
    assert ok((0.0, 0.6, 3.1), prev, 10.05)      # 34 deg after 50 ms: within 0.75 rad
    assert not ok((0.6, 0.0, 3.1), prev, 10.01)  # 34 deg of roll in 10 ms
    assert ok((math.radians(3), 0.0, 3.1), prev, 10.01)


def test_unknown_required_stream_is_an_error():
    with pytest.raises(ValueError, match="unknown stream"):
        default_needs(100.0, required=("ATTITUDE", "NO_SUCH"))


# ----------------------------------------------------------------------------- ClockSync (TIMESYNC)
def _trips(cs, t0, seconds, offset_fn, rate_hz=2.0, seed=0):
    import numpy as np

    rng = np.random.default_rng(seed)
    jumps = 0
    for k in range(int(seconds * rate_hz)):
        t = t0 + k / rate_hz
        rtt = 0.001 + rng.exponential(0.004)            # loopback or a serial link: a few ms, sometimes more
        asym = rng.uniform(-0.5, 0.5) * (rtt - 0.001)   # the delay's asymmetry grows with the trip
        jumps += cs.add(t, rtt, offset_fn(t) + asym)
    return jumps


def test_clock_sync_constant_offset():
    from padpose.clocksync import ClockSync

    cs = ClockSync()
    assert cs.offset_at(0.0) is None
    assert _trips(cs, 1000.0, 20, lambda t: -123.456) == 0
    assert abs(cs.offset_at(1020.0) - (-123.456)) < 0.001
    assert abs(cs.drift) < 1e-3


def test_clock_sync_follows_a_drifting_clock():
    """A simulator running at 95 % of real time: the offset falls 50 ms a second. The mapping must stay
    within a few ms, including half a second after the last round trip."""
    from padpose.clocksync import ClockSync

    cs = ClockSync()
    off = lambda t: -500.0 - 0.05 * (t - 1000.0)  # noqa: E731
    assert _trips(cs, 1000.0, 30, off) == 0
    t_last = 1000.0 + 29.5
    for dt in (0.0, 0.5):
        assert abs(cs.offset_at(t_last + dt) - off(t_last + dt)) < 0.004
    assert abs(cs.drift - (-0.05)) < 0.005


def test_clock_sync_restart_is_a_jump():
    from padpose.clocksync import ClockSync

    cs = ClockSync()
    _trips(cs, 1000.0, 10, lambda t: -500.0)
    assert cs.add(1011.0, 0.002, -1011.0 + 0.5) is True  # the autopilot's boot clock began again
    assert abs(cs.offset_at(1011.0) - (-1010.5)) < 1e-9
    assert len(cs.samples) == 1


def test_history_out_of_order_sample_into_a_full_history():
    """A sample older than the newest, arriving when the history is full, is inserted (the oldest goes),
    never an IndexError in the link's receive thread."""
    from padpose.mavlink import History

    h = History(maxlen=100)
    for k in range(100):
        h.add(float(k), (float(k),))
    h.add(50.5, (50.5,))
    assert len(h) == 100 and list(h.t)[:2] == [1.0, 2.0] and abs(h.at(50.5)[0] - 50.5) < 1e-12
    h.add(0.5, (0.5,))  # older than all kept: dropped
    assert len(h) <= 100 and h.t[0] >= 1.0
