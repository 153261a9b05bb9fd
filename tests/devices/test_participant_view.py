"""Where the synthetic driver looks: its near and far points on the route, and the noise on the
angles it reads. The points slide along the route with the driver (between two of the route's
samples they are on the segment joining them); the driver of before put them on the samples, so
they jumped a sample each time the nearest one changed, a sawtooth in its steering."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.sim.camera import CameraView
from devices.sim.master import SimMaster
from devices.sim.participant import (
    ParticipantParams,
    SyntheticParticipant,
    route_angle,
    route_place,
)
from devices.sim.profiles import PROFILES
from study.protocol import load_protocol
from study.trial import TrialSetup, participant_params, run_trial

from ..strategies import angles


@settings(max_examples=200, deadline=None)
@given(
    angles,
    st.floats(0.005, 0.05),
    st.floats(0.0, 39.0),
    st.floats(-0.3, 0.3),
)
def test_route_place_is_where_the_point_projects_on_a_straight_route(
    direction: float, spacing: float, along: float, off: float
) -> None:
    c, s = math.cos(direction), math.sin(direction)
    k = np.arange(40.0) * spacing
    route = np.column_stack([1.0 + k * c, -2.0 + k * s])
    x = 1.0 + along * spacing * c - off * s
    y = -2.0 + along * spacing * s + off * c
    nearest = int(np.argmin(np.hypot(route[:, 0] - x, route[:, 1] - y)))
    assert math.isclose(route_place(route, nearest, x, y), along, abs_tol=1e-6)
    # and from a list of samples (the Python driver's) the same
    assert route_place(route.tolist(), nearest, x, y) == route_place(route, nearest, x, y)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=30),
    st.floats(0.0, 40.0),
    st.floats(-6, 6),
    st.floats(-6, 6),
    angles,
)
def test_route_angle_looks_at_the_point_between_the_samples(
    points: list[tuple[float, float]], place: float, x: float, y: float, heading: float
) -> None:
    route = np.array(points)
    n = len(route)
    at = min(place, n - 1.0)
    rx = float(np.interp(at, np.arange(n), route[:, 0]))
    ry = float(np.interp(at, np.arange(n), route[:, 1]))
    if math.hypot(rx - x, ry - y) < 1e-3:
        return  # the viewer on the point itself: no direction to look in
    a = route_angle(route, place, x, y, heading)
    assert -math.pi <= a <= math.pi
    # the direction it gives, turned back by the heading, is the direction to the point
    want = math.atan2(ry - y, rx - x)
    turned = a + heading
    assert math.isclose(math.cos(turned), math.cos(want), abs_tol=1e-6)
    assert math.isclose(math.sin(turned), math.sin(want), abs_tol=1e-6)


def _driver(route: np.ndarray, **params: float) -> SyntheticParticipant:
    p = dataclasses.replace(participant_params(3, 2), lapse_rate=0.0, **params)
    return SyntheticParticipant(
        p, route, 1.6, 1.2, 0.575, False, False, np.random.default_rng(5),
        master=SimMaster(PROFILES["lab"].master, 1000),
    )  # fmt: skip


def test_the_points_slide_where_the_samples_jump() -> None:
    # A driver going round a 1 m circle of 2 cm samples, 1 mm per look, on the route's heading:
    # its near point's angle is constant (the circle looks the same from everywhere on it). On
    # the samples it saws: it falls behind as the driver nears the sample and jumps back.
    t = np.arange(0.0, 2.0, 0.02)  # rad along the circle, 2 cm apart
    route = np.column_stack([np.sin(t), 1.0 - np.cos(t)])
    near = {}
    for sliding in (0.0, 1.0):
        driver = _driver(route, sliding_points=sliding, view_noise=0.0, near_distance=0.4)
        seen = []
        for k in range(400):
            u = 0.1 + k * 0.001  # rad (1 m radius: m) along the circle
            view = CameraView(k * 33_333_333, math.sin(u), 1.0 - math.cos(u), u, 0.8)
            driver.see(k * 33_333_333, view)
            seen.append(driver._theta_near)
        near[sliding] = np.array(seen)
    # the chord to a point 0.4 rad of arc ahead is 0.2 rad off the tangent
    assert np.allclose(near[1.0], 0.2, atol=1e-3)
    steps = np.abs(np.diff(near[0.0]))
    assert steps.max() > 0.008  # a jump of a sample (0.01 rad of angle) at each sample
    assert np.abs(np.diff(near[1.0])).max() < 1e-4


def test_a_noisy_view_reads_the_angles_with_that_spread() -> None:
    route = np.column_stack([np.linspace(0.0, 100.0, 5001), np.full(5001, 0.1)])
    for noise in (0.0, 0.01):
        driver = _driver(route, view_noise=noise, sliding_points=1.0)
        seen = []
        for k in range(3000):  # standing still, looking along x at a route 10 cm to its left
            driver.see(k * 33_333_333, CameraView(k * 33_333_333, 0.0, 0.0, 0.0, 0.8))
            seen.append((driver._theta_near, driver._theta_far))
        near, far = np.array(seen).T
        want_near = math.atan2(0.1, driver.p.near_distance)
        if noise == 0.0:
            assert np.all(near == near[0])
            assert math.isclose(near[0], want_near, abs_tol=1e-9)
        else:  # 3000 looks: the std within 4 %, the mean within 4 standard errors
            for angle in (near, far):
                assert abs(np.std(angle) / noise - 1.0) < 0.04
            assert abs(np.mean(near) - want_near) < 4 * noise / math.sqrt(3000)
            assert abs(np.corrcoef(near, far)[0, 1]) < 0.1  # each angle its own noise


def _xh_band(setup: TrialSetup) -> float:
    """RMS of the handle's sideways position in 4-10 Hz, m (the command space's metres)."""
    r = run_trial(setup)
    xh = r.signals["xh"]
    dt = float(np.median(np.diff(r.signals["t"])))
    f = np.fft.rfftfreq(xh.size, dt)
    power = np.abs(np.fft.rfft(xh - xh.mean())) ** 2
    return float(np.sqrt(2.0 * power[(f >= 4.0) & (f < 10.0)].sum()) / xh.size)


def test_sliding_points_take_the_sawtooth_out_of_the_steering() -> None:
    # The same expert, trial and seeds, no motor noise or drift: with its points on the route's
    # samples its handle saws at the rate the samples pass (8 Hz at 0.16 m/s); sliding, not.
    perf = load_protocol("performance")
    p = dataclasses.replace(
        perf.population.draw(np.random.default_rng([1, 1, 0])), motor_noise=0.0, hand_drift=0.0,
        view_noise=0.0, lapse_rate=0.0,
    )  # fmt: skip
    band = {}
    for sliding in (0.0, 1.0):
        setup = TrialSetup(
            condition="NH/NV", seed=4, participant=1, time_limit=30.0, controller=perf.controller,
            participant_params=dataclasses.replace(p, sliding_points=sliding), degrade=False,
            high_gain=perf.high_gain, low_gain=perf.low_gain, kh=0.0,
        )  # fmt: skip
        band[sliding] = _xh_band(setup)
    assert band[1.0] < 0.5 * band[0.0], band  # 0.68 against 1.93 mm
    assert ParticipantParams.sliding_points == 0.0  # the default keeps the driver of before
    assert ParticipantParams.view_noise == 0.0
