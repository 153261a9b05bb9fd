"""The simulated robots, motion capture and master device."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller.kinematics import product_step
from devices.robot_model import DriveGeometry, quantise
from devices.sim.master import SimMaster
from devices.sim.mocap import SimMocap, dropout_mask
from devices.sim.profiles import IDEAL, LAB
from devices.sim.robots import SimRobots

Q0 = (0.575, 0.0, 0.0, 0.0, 0.0, 0.0)


def _robots(profile=IDEAL.robot, seed: int = 0) -> SimRobots:  # type: ignore[no-untyped-def]
    return SimRobots(profile, Q0, 1000, np.random.default_rng(seed), 5.0)


def test_ideal_robots_follow_the_exact_arcs() -> None:
    robots = _robots()
    u = (0.2, 0.5, 0.15, -0.3)
    robots.send(0, u)
    q = Q0
    for k in range(2000):
        robots.advance(k * 1_000_000)
        q = product_step(q, u, 0.001)
    np.testing.assert_allclose(robots.pose(), q, atol=1e-12)


def test_wheel_speed_limit_and_pwm_quantisation() -> None:
    g = DriveGeometry(0.035, 0.22, 14.0)
    assert g.wheel_speeds(10.0, 0.0) == (14.0, 14.0)  # clipped
    left, right = g.wheel_speeds(0.1, 1.0)
    assert g.body_speeds(left, right) == pytest.approx((0.1, 1.0))
    levels = LAB.robot.pwm_levels
    step = 28.0 / (levels - 1)
    for w in (-14.0, -3.3, 0.0, 0.07, 13.99, 14.0):
        qv = quantise(w, 14.0, levels)
        assert abs(qv - w) <= step / 2 + 1e-12
        assert ((qv + 14.0) / step) == pytest.approx(round((qv + 14.0) / step))
    assert g.max_speed == pytest.approx(0.49)


def test_motor_lag_and_radio_latency() -> None:
    profile = dataclasses.replace(LAB.robot, slip_std=0.0, pwm_levels=0)
    robots = _robots(profile)
    robots.send(0, (0.35, 0.0, 0.35, 0.0))
    target = 0.35 / profile.wheel_radius
    lat_ms = round(profile.radio_latency * 1000)
    tau_ms = round(profile.motor_time_constant * 1000)
    speeds = []
    for k in range(200):
        robots.advance(k * 1_000_000)
        speeds.append(robots.wheels[0])
    assert speeds[lat_ms - 1] == 0.0  # nothing before the radio delivers
    assert speeds[lat_ms] > 0.0
    # First-order lag: 1 - 1/e of the step one time constant after delivery.
    assert speeds[lat_ms + tau_ms - 1] / target == pytest.approx(1 - math.exp(-1), abs=0.02)
    assert speeds[-1] / target == pytest.approx(1.0, abs=1e-3)


def test_robots_are_seeded() -> None:
    runs = []
    for _ in range(2):
        robots = _robots(LAB.robot, seed=5)
        robots.send(0, (0.2, 0.3, 0.2, 0.1))
        for k in range(500):
            robots.advance(k * 1_000_000)
        runs.append(robots.pose())
    assert runs[0] == runs[1]
    other = _robots(LAB.robot, seed=6)
    other.send(0, (0.2, 0.3, 0.2, 0.1))
    for k in range(500):
        other.advance(k * 1_000_000)
    assert other.pose() != runs[0]  # slip differs


def test_dropout_mask_statistics() -> None:
    p = LAB.mocap
    mask = dropout_mask(p, 240 * 600, np.random.default_rng(1))
    # Runs of dropped frames never exceed the 100 ms burst limit (plus a coinciding single).
    runs, n = [], 0
    for m in mask.tolist():
        if m:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    assert max(runs) <= int(p.burst_max * p.rate_hz) + 2
    assert 0.01 < mask.mean() < 0.06
    assert sum(r >= 10 for r in runs) > 10  # real bursts happen


def _servo(std: float = 0.16, seed: int = 3) -> SimRobots:
    """The ideal robots with only the wheels' speed error (and no lag: the wheel is its
    command), over 40 s."""
    profile = dataclasses.replace(IDEAL.robot, speed_error_std=std, speed_error_time=1.0)
    return SimRobots(profile, Q0, 1000, np.random.default_rng(seed), 40.0)


def test_the_wheels_speed_error_is_added_whatever_the_speed_and_fades_as_a_wheel_stops() -> None:
    """A profile's speed error adds the same rad/s to a wheel at 3 and at 12 rad/s (the traction
    scales with the speed), with the uniform law's std and bound; a wheel at half the onset gets
    half of it; a stopped robot stands (a velocity servo holds a wheel it is not told to turn)."""
    r, half = IDEAL.robot.wheel_radius, 0.5 * IDEAL.robot.track
    errors = {}
    for wheel in (3.0, 12.0, 0.5, 0.0):
        robots = _servo()
        robots.send(0, (wheel * r, 0.0, wheel * r, 0.0))
        got = []
        for k in range(40_000):
            before = list(robots.pose())
            robots.advance(k * 1_000_000)
            after = robots.pose()
            # robot 2's ground speed and turning rate give its two wheels' ground speeds
            v = math.hypot(after[3] - before[3], after[4] - before[4]) / 0.001
            w = (after[5] - before[5]) / 0.001
            got.append(((v - half * w) / r - wheel, (v + half * w) / r - wheel))
        errors[wheel] = np.array(got)
    assert robots.offset is not None
    drawn = robots.offset[:40_000, 2:4]  # the same draws in every run (the same seed)
    assert np.allclose(errors[3.0], drawn, atol=1e-6)
    assert np.allclose(errors[12.0], drawn, atol=1e-6)  # not 4 times as large
    assert np.allclose(errors[0.5], 0.5 * drawn, atol=1e-6)  # onset 1 rad/s
    assert np.max(np.abs(errors[0.0])) < 1e-9
    assert robots.pose()[3] == Q0[3]  # a robot told to stand stands
    big = _servo(seed=4).offset
    assert big is not None
    assert np.allclose(big.std(axis=0), 0.16, rtol=0.25)  # 40 correlation times
    assert np.max(np.abs(big)) <= math.sqrt(3.0) * 0.16


def test_the_wheels_speed_error_leaves_the_lab_streams_before_it_and_needs_an_onset() -> None:
    """The error is drawn after the slip and the traction, so a profile with it has the same
    slip and traction as one without; an onset of 0 is refused with a clear error."""
    with_error = dataclasses.replace(LAB.robot, speed_error_std=0.1)
    a = SimRobots(LAB.robot, Q0, 1000, np.random.default_rng(9), 5.0)
    b = SimRobots(with_error, Q0, 1000, np.random.default_rng(9), 5.0)
    assert a.slip is not None
    assert b.slip is not None
    assert np.array_equal(a.slip, b.slip)
    assert a.offset is None
    assert b.offset is not None
    bad = dataclasses.replace(with_error, speed_error_onset=0.0)
    with pytest.raises(ValueError, match="speed_error_onset: must be > 0"):
        SimRobots(bad, Q0, 1000, np.random.default_rng(9), 5.0)


def test_mocap_noise_latency_and_rate() -> None:
    q = (1.0, 2.0, 3.0, 4.0, 5.0, -3.1)
    mocap = SimMocap(LAB.mocap, lambda: q, np.random.default_rng(2), 20.0)
    lat = round(LAB.mocap.latency * 1e9)
    frames = []
    for k in range(240 * 10):
        t = round(k * 1e9 / 240)
        mocap.capture(t)
        got = mocap.poll(t + lat - 1)
        frames.extend(mocap.poll(t + lat))
        assert all(f.t_ns + lat <= t + lat - 1 for f in got)
    assert len(frames) == 2 * 2400
    xs = np.array([f.x for f in frames if f.robot == 1 and f.valid])
    assert np.std(xs) == pytest.approx(LAB.mocap.position_noise, rel=0.1)
    assert np.mean(xs) == pytest.approx(1.0, abs=1e-4)
    yaws = np.array([f.yaw for f in frames if f.robot == 2])
    assert np.all((yaws >= -math.pi) & (yaws < math.pi))  # wrapped, like VICON


def test_master_device_mass_damping_wall_and_force_limit() -> None:
    m = SimMaster(LAB.master, 1000)
    m.apply_force(0, 100.0, 0.0)
    assert math.hypot(m.fx, m.fy) == pytest.approx(LAB.master.force_limit)
    # A hand spring of 200 N/m holding the handle at the centre against 2 N: 1 cm deflection.
    m.apply_force(0, 2.0, 0.0)
    for _ in range(5000):
        m.advance(-200.0 * m.x - 5.0 * m.vx, -200.0 * m.y - 5.0 * m.vy)
    assert m.x == pytest.approx(0.01, abs=1e-5)
    # Pushed hard outward, the handle stops at the workspace edge (stiff spring).
    m.apply_force(0, 12.0, 0.0)
    for _ in range(5000):
        m.advance(0.0, 0.0)
    assert LAB.master.workspace_radius < m.x < LAB.master.workspace_radius + 0.005
    x, _ = m.read(0)
    assert x == pytest.approx(m.x, abs=LAB.master.resolution)


def test_the_traction_variation_has_its_std_and_correlation_time() -> None:
    """The slow traction process is Ornstein-Uhlenbeck: its std as asked, its autocorrelation
    exp(-lag / tau) (checked over 2,000 correlation times), continuous between its 10 ms draws."""
    import math

    from devices.sim.robots import traction

    tau, std, dt = 1.0, 0.06, 0.001
    x = traction(np.random.default_rng(5), 2_000_000, dt, std, tau)
    assert x.shape == (2_000_000, 4)
    assert np.allclose(x.std(axis=0), std, rtol=0.1)
    for lag_s in (0.5, 1.0, 2.0):
        lag = round(lag_s / dt)
        r = np.mean([np.corrcoef(x[:-lag, i], x[lag:, i])[0, 1] for i in range(4)])
        assert abs(r - math.exp(-lag_s / tau)) < 0.06, (lag_s, r)
    assert np.max(np.abs(np.diff(x, axis=0))) < 0.01 * std * 10  # no jumps at the 10 ms draws


def test_the_bounded_traction_variation_is_uniform_with_the_same_std_and_correlation() -> None:
    """``shape="uniform"``: the same random numbers mapped to a uniform law of the same std,
    never beyond +-sqrt(3) std, flat between (each tenth of the range holds a tenth of the
    time), its autocorrelation (6/pi) asin(rho/2) of the normal process's rho = exp(-lag/tau),
    and an increasing function of the normal process, value by value."""
    import math

    from devices.sim.robots import traction

    tau, std, dt, n = 1.0, 0.06, 0.001, 2_000_000
    normal = traction(np.random.default_rng(5), n, dt, std, tau)
    x = traction(np.random.default_rng(5), n, dt, std, tau, "uniform")
    bound = math.sqrt(3.0) * std
    assert np.max(np.abs(x)) <= bound
    assert np.allclose(x.std(axis=0), std, rtol=0.1)
    share, _ = np.histogram(x, bins=10, range=(-bound, bound))
    assert np.allclose(share / x.size, 0.1, atol=0.02)
    for lag_s in (0.5, 1.0, 2.0):
        lag = round(lag_s / dt)
        r = np.mean([np.corrcoef(x[:-lag, i], x[lag:, i])[0, 1] for i in range(4)])
        rho = math.exp(-lag_s / tau)
        assert abs(r - 6.0 / math.pi * math.asin(rho / 2.0)) < 0.06, (lag_s, r)
    # drawn every 10 ms and interpolated: at the draws it is the normal value mapped
    at = slice(0, n, 10)
    assert np.allclose(x[at], bound * np.vectorize(math.erf)(normal[at] / (std * math.sqrt(2))))
    with pytest.raises(ValueError, match="traction shape"):
        traction(np.random.default_rng(5), 100, dt, std, tau, "cauchy")
