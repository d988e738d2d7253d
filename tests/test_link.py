"""The link's attitude history: across a stall in the autopilot's stream the attitude follows the body rates
the autopilot sends (MAVLink ATTITUDE's rollspeed/pitchspeed/yawspeed), and a gap is bridged only as far as
the rates it has make it safe. Truth: an attitude that turns as a sinusoid, known at every instant."""
from __future__ import annotations

import math

import numpy as np
import pytest

from padpose.link import LinkState, euler_rates

AMP = np.radians([10.0, 15.0, 20.0])    # roll, pitch, yaw amplitudes
W = np.array([2.0, 3.0, 1.5])           # rad/s: pitch turns at up to 45 deg/s, as the demo's flight does


def truth(t):
    rpy = AMP * np.sin(W * t)
    rate = AMP * W * np.cos(W * t)
    return rpy, rate


def body_rates(rpy, rate):
    (roll, pitch, _), (dr, dp, dy) = rpy, rate
    return (dr - dy * math.sin(pitch), dp * math.cos(roll) + dy * math.sin(roll) * math.cos(pitch),
            -dp * math.sin(roll) + dy * math.cos(roll) * math.cos(pitch))


def test_euler_rates_undo_the_body_rates():
    from padpose.link import body_rates as link_body_rates

    for t in np.linspace(0.0, 3.0, 13):
        rpy, rate = truth(t)
        assert euler_rates(rpy[0], rpy[1], *body_rates(rpy, rate)) == pytest.approx(rate, abs=1e-12)
        assert link_body_rates(rpy[0], rpy[1], *rate) == pytest.approx(body_rates(rpy, rate), abs=1e-12)


def _stalled_link(gap_s, with_rates=True, rates_scale=1.0, stall_at=1.0):
    """A 50 Hz ATTITUDE stream that stalls for gap_s seconds at stall_at."""
    link = LinkState()
    t = 0.0
    while t < 3.0:
        if not stall_at < t < stall_at + gap_s:
            rpy, rate = truth(t)
            w = np.array(body_rates(rpy, rate)) * rates_scale if with_rates else None
            link.add_attitude(t, rpy, w)
        t = round(t + 0.02, 6)
    return link


def _worst_error_deg(link, gap_s, stall_at=1.0):
    errs = []
    for t in np.linspace(stall_at + 0.01, stall_at + gap_s - 0.01, 25):
        a = link.attitude_at(t)
        if a is None:
            return None
        errs.append(np.max(np.abs(np.degrees(np.array([a.roll, a.pitch, a.yaw]) - truth(t)[0]))))
    return float(max(errs))


def test_a_stall_is_bridged_by_the_autopilot_s_body_rates():
    # 0.4 s without ATTITUDE while the vehicle pitches at up to 45 deg/s: the cubic through the rates is
    # within 0.1 deg; straight lines between the samples are off by over a degree.
    err = _worst_error_deg(_stalled_link(0.4), 0.4)
    assert err is not None and err < 0.1
    # the same stall with the rates scaled by 1.05 (a gyro's scale error): still within 0.2 deg
    assert _worst_error_deg(_stalled_link(0.4, rates_scale=1.05), 0.4) < 0.2
    link = _stalled_link(0.4)
    link.attitude.rate_cols = {}
    assert _worst_error_deg(link, 0.4) > 1.0  # linear, for comparison


def test_without_rates_that_fit_the_motion_a_long_stall_gives_no_attitude():
    # rates missing, or zeros from a sender that does not fill them, while the vehicle turns: the gap is
    # bridged linearly only up to max_linear_gap_s (0.25 s)
    for kind in ({"with_rates": False}, {"rates_scale": 0.0}):
        link = _stalled_link(0.4, **kind)
        assert link.attitude.max_linear_gap_s == 0.25
        assert _worst_error_deg(link, 0.4) is None
        err = _worst_error_deg(_stalled_link(0.2, **kind), 0.2)
        assert err is not None and err < 1.0
    # past max_gap_s (0.5 s) even good rates bridge nothing
    assert _worst_error_deg(_stalled_link(0.6), 0.6) is None


def test_a_still_vehicle_s_gyro_noise_does_not_stop_the_bridge():
    link = LinkState()
    rng = np.random.default_rng(3)
    for t in list(np.arange(0.0, 1.0, 0.02)) + list(np.arange(1.4, 2.0, 0.02)):
        link.add_attitude(float(t), (0.01, -0.02, 1.0), rng.normal(0.0, 0.005, 3))  # 0.3 deg/s noise
    a = link.attitude_at(1.2)
    assert a is not None and a.pitch == pytest.approx(-0.02, abs=2e-3) and a.yaw == pytest.approx(1.0, abs=2e-3)


def test_a_sample_at_the_time_asked_is_taken_however_far_its_neighbours_are():
    link = LinkState()
    for t in (0.0, 0.5, 1.0):  # a 2 fps stream without rates, as `padpose demo --fps 2` feeds it
        link.add_attitude(t, (0.1 * t, 0.2, 0.3))
    a = link.attitude_at(0.5)
    assert a is not None and a.roll == pytest.approx(0.05)
    assert link.attitude_at(0.7) is None  # between them: a 0.5 s gap without rates is not bridged


def test_the_test_autopilot_s_body_rates_are_those_of_its_own_attitude():
    from mavpeer import body_rates as peer_rates, truth_state

    for t in (0.3, 1.7, 4.2):
        rpy = np.array(truth_state(t)[:3])
        num = (np.array(truth_state(t + 1e-6)[:3]) - np.array(truth_state(t - 1e-6)[:3])) / 2e-6
        assert euler_rates(rpy[0], rpy[1], *peer_rates(t)) == pytest.approx(num, abs=1e-6)
