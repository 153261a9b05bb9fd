"""The robots' firmware under simavr, its UART on a pseudo-terminal, driven by the host driver
through pyserial (Debian's simavr, libsimavr-dev, libsimavrparts1, gcc-avr and avr-libc, which the
test command installs). simavr's time is not wall time: the tests assert order, counts and
simulated cycles (16 MHz), never wall-clock timing."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices.interfaces import RobotDrive
from devices.robot_link import (
    FRAME_SIZE,
    LEVEL_MAX,
    NEUTRAL,
    AckReader,
    ack,
    crc8,
    decode,
    duty,
    encode,
    level,
    link_share,
)
from devices.robot_model import DriveGeometry
from devices.serial_robots import LinkError, RobotLink, SerialRobots
from tests.devices.avr import Robot, build
from tests.realtime import realtime

GEOMETRY = DriveGeometry(0.035, 0.22, 14.0)
CYCLES_PER_MS = 16_000


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The firmware (avr-gcc) and the simavr harness (gcc), built from the sources."""
    return build(tmp_path_factory.mktemp("firmware"))


@pytest.fixture
def robot(built: tuple[Path, Path]) -> Iterator[Robot]:
    r = Robot(built)
    yield r
    r.kill()


def _wait(cond: Callable[[], bool], timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.002)


def _states(robot: Robot) -> list[tuple[int, int]]:
    return [(a, b) for a, b, _ in robot.pwm]


@realtime
def test_every_frames_commands_reach_the_pwm_registers(robot: Robot) -> None:
    link = RobotLink(robot.pty, GEOMETRY, ack_timeout_s=10.0)
    rng = np.random.default_rng(3)
    sent = []
    for _ in range(40):
        left, right = (int(v) for v in rng.integers(-LEVEL_MAX, LEVEL_MAX + 1, size=2))
        if abs(left) < 10 or abs(right) < 10:
            continue  # a level within 10 of 0 sets the neutral duty: no change to see
        before = link.acked
        link.send_levels(left, right)

        def took(b: int = before) -> bool:
            link.poll()
            return link.acked > b

        _wait(took)  # the robot acknowledged it
        sent.append((duty(left), duty(right)))
    _wait(lambda: _states(robot)[-1] == (NEUTRAL, NEUTRAL))  # the watchdog, at the end
    states = _states(robot)
    # each frame's pair appears, in the order sent (the watchdog may return to neutral between)
    k = 0
    for pair in sent:
        while states[k] != pair:
            k += 1
        k += 1
    assert link.acked == len(sent)
    assert link.fault() is None
    link.close()


def test_bad_crcs_and_garbage_are_skipped_and_the_parser_resynchronises(robot: Robot) -> None:
    link = RobotLink(robot.pty, GEOMETRY, ack_timeout_s=10.0)
    acks = AckReader()
    port = link.port
    good = encode(7, 400, -300)
    bad = bytearray(encode(8, -900, 900))
    bad[6] ^= 0x5A  # a corrupted CRC
    garbage = bytes([0x00, 0xA5, 0x13, 0xA5, 0xFF, 0x42, 0xA5])  # start bytes in the noise
    port.write(garbage + bytes(bad) + garbage + good)
    seen: list[int] = []

    def acked(seq: int) -> bool:
        seen.extend(acks.feed(port.read(64)))
        return seq in seen

    _wait(lambda: acked(7))
    assert seen == [7]  # only the good frame was taken
    _wait(lambda: (duty(400), duty(-300)) in _states(robot))
    assert (duty(-900), duty(900)) not in _states(robot)
    # and a frame whose start byte follows a failed one is found
    port.write(bytes(bad)[:3] + encode(9, -500, 500))
    _wait(lambda: acked(9))
    assert seen == [7, 9]
    _wait(lambda: (duty(-500), duty(500)) in _states(robot))
    link.close()


def test_the_watchdog_stops_the_motors_100_ms_after_the_last_frame(robot: Robot) -> None:
    link = RobotLink(robot.pty, GEOMETRY, ack_timeout_s=10.0)
    link.send_levels(800, 600)
    _wait(lambda: (duty(800), duty(600)) in _states(robot))
    _wait(lambda: _states(robot)[-1] == (NEUTRAL, NEUTRAL))
    set_at = next(c for a, b, c in robot.pwm if (a, b) == (duty(800), duty(600)))
    stop_at = robot.pwm[-1][2]
    quiet_ms = (stop_at - set_at) / CYCLES_PER_MS
    assert 99.0 <= quiet_ms <= 101.5  # simulated time: the 1 kHz tick's phase is in the margin
    link.close()


@realtime
def test_an_idle_robot_sleeps_and_answers_every_frame(built: tuple[Path, Path]) -> None:
    """The firmware idles between bytes (sleep mode IDLE), so an emulated Uno in real time takes
    a small share of a core (a busy-polling one took 60 %), and still answers every frame."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = Robot(built, realtime=True)
    try:
        link = RobotLink(r.pty, GEOMETRY, ack_timeout_s=10.0)
        t0 = time.monotonic()

        def acked() -> bool:
            link.poll()
            return link.acked > sent

        for sent in range(20):  # 20 frames over 2 s of wall time, each acknowledged
            link.send_levels(300 + sent, -300 - sent)
            _wait(acked)
            time.sleep(0.1)
        wall = time.monotonic() - t0
        link.close()
    finally:
        r.kill()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert link.acked == 20
    # measured 0.3 s of CPU in 5 s; the busy-polling firmware took 1.9 s in 2.1 s
    assert cpu < 0.25 * wall, (cpu, wall)


def test_a_link_cut_mid_trial_ends_the_attempt_as_aborted(robot: Robot) -> None:
    """The real trial loop on the simulated lab, its wheel commands also sent to the firmware;
    the harness killed mid-trial (the radio gone): the attempt ends aborted with the reason."""
    from study.lab import simulated_lab
    from study.trial import TrialSetup, run_trial

    setup = TrialSetup(condition="NH/NV", seed=1, time_limit=20.0)
    lab = simulated_lab(setup, wall_clock=True)
    # Two simavr processes share two cores with the test: a starved emulator can go 100 ms
    # without answering (seen once in CI), which the driver rightly calls a dead link. The test
    # is about the cut, so the acknowledgements get 0.5 s; the cut shows as a failed write.
    links = SerialRobots(
        RobotLink(robot.pty, GEOMETRY, ack_timeout_s=0.5),
        RobotLink(_second_pty(robot), GEOMETRY, ack_timeout_s=0.5),
    )
    lab.drive = _Tee(lab.drive, links)
    threading.Timer(1.5, robot.kill).start()
    result = run_trial(setup, lab=lab)
    assert result.outcome == "abort"
    assert result.reason.startswith("robot link ")
    assert 1.0 < result.time < 2.5  # the cut at 1.5 s of wall time, the trial's clock near it
    assert links.links[0].acked > 100  # it was acknowledging before the cut
    links.close()


_others: list[Robot] = []


def _second_pty(robot: Robot) -> str:
    """A second robot (its own harness), kept alive for the test's duration."""
    other = Robot(robot.built)
    _others.append(other)
    return other.pty


@pytest.fixture(autouse=True)
def _cleanup() -> Iterator[None]:
    yield
    while _others:
        _others.pop().kill()


@dataclasses.dataclass
class _Tee:
    """The simulated robots (the world's physics) and the serial robots, told the same."""

    sim: RobotDrive
    real: SerialRobots

    def send(self, now_ns: int, u: tuple[float, float, float, float]) -> None:
        self.sim.send(now_ns, u)
        self.real.send(now_ns, u)

    def stop(self, now_ns: int) -> None:
        self.sim.stop(now_ns)
        self.real.stop(now_ns)

    def fault(self) -> str | None:
        return self.real.fault()


def test_a_missing_port_is_one_clear_error() -> None:
    with pytest.raises(LinkError, match="robot port /dev/no-such-port: cannot open"):
        RobotLink("/dev/no-such-port", GEOMETRY)


@given(st.integers(0, 255), st.integers(-32768, 32767), st.integers(-32768, 32767))
def test_a_frame_decodes_to_what_was_encoded_and_any_flipped_bit_is_caught(
    seq: int, left: int, right: int
) -> None:
    frame = encode(seq, left, right)
    assert len(frame) == FRAME_SIZE
    assert decode(frame) == (seq, left, right)
    for i in range(1, FRAME_SIZE):  # every single-bit error in the body or the CRC
        for bit in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << bit
            assert decode(bytes(bad)) is None


def test_crc8_check_value_and_acks() -> None:
    # CRC-8 (poly 0x07, init 0, no reflection, no xor-out): the standard check value of
    # "123456789" is 0xF4 (the CRC catalogue's CRC-8/SMBUS)
    assert crc8(b"123456789") == 0xF4
    reader = AckReader()
    assert reader.feed(b"\x00\x5a" + ack(3)[1:] + b"\xff" + ack(4) + ack(5)[:2]) == [3, 4]
    assert reader.feed(ack(5)[2:]) == [5]


@given(st.floats(-50.0, 50.0))
def test_levels_and_duty_span_the_amplifiers_range(w: float) -> None:
    k = level(w, 14.0)
    assert -LEVEL_MAX <= k <= LEVEL_MAX
    if abs(w) <= 14.0:
        assert abs(k - 1000 * w / 14.0) <= 0.5
    d = duty(k)
    assert 26 <= d <= 230
    # 102 steps each way: a level moves the duty once it is worth a whole step (1000/102 = 9.8)
    if k >= 10:
        assert d > NEUTRAL
    elif k <= -10:
        assert d < NEUTRAL
    else:
        assert d == NEUTRAL


def test_the_frame_fits_the_radio_at_500_hz() -> None:
    assert link_share(500) <= 0.70  # 7 bytes x 10 bits x 500 / 57600 = 0.61


class _EchoPort:
    """A serial port whose robot acknowledges every frame at once (or, ``answer = False``, not)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.answer = True
        self.takes: int | None = None  #: bytes the port takes per write (None: all)
        self._back = b""

    def write(self, frame: bytes) -> int:
        if self.takes is not None:
            return self.takes
        got = decode(frame)
        if got is not None and self.answer:
            self._back += ack(got[0])
        return len(frame)

    @property
    def in_waiting(self) -> int:
        return len(self._back)

    def read(self, n: int) -> bytes:
        out, self._back = self._back[:n], self._back[n:]
        return out

    def close(self) -> None:
        pass


def test_a_pause_between_trials_is_not_a_dead_link() -> None:
    now = [0.0]
    port = _EchoPort()
    link = RobotLink(
        "echo", GEOMETRY, ack_timeout_s=0.1, clock=lambda: now[0], opener=lambda *a, **k: port
    )
    for _ in range(10):
        link.send(0.1, 0.0)
        now[0] += 0.002
    assert link.fault() is None
    now[0] += 120.0  # the forms between two trials
    port.answer = False  # the robot's first acknowledgement is still on its way
    link.send(0.1, 0.0)
    assert link.fault() is None  # awaited from this frame, not from two minutes ago
    now[0] += 0.05
    link.send(0.1, 0.0)
    assert link.fault() is None
    now[0] += 0.06  # 110 ms since the first frame after the pause, none acknowledged
    assert link.fault() == "robot link echo: no acknowledgement for 110 ms"
    assert link.round_trips
    assert max(link.round_trips) == 0.0  # the echo answered at once


def test_a_port_that_takes_no_data_is_a_dead_link() -> None:
    """The radio's buffer full: writes go through partly or not at all. A moment of that is
    survived (the firmware resynchronises after a cut frame); 20 ms of it is a dead link."""
    now = [0.0]
    port = _EchoPort()
    link = RobotLink("full", GEOMETRY, clock=lambda: now[0], opener=lambda *a, **k: port)
    link.send(0.1, 0.0)
    port.takes = 3  # a partial write, then none
    link.send(0.1, 0.0)
    now[0] += 0.015
    port.takes = 0
    link.send(0.1, 0.0)
    assert link.fault() is None  # 15 ms: the radio may catch up
    now[0] += 0.01
    link.send(0.1, 0.0)
    assert link.fault() == (
        "robot link full: the port took no data for 25 ms (the radio is not taking data)"
    )
    assert link.sent == 1  # the refused frames were not counted as sent


class _SlowRobotPort(_EchoPort):
    """A serial port whose robot takes one frame every ``per_frame_s`` of ``clock`` (slower than
    the loop sends them: an emulator or a radio that falls behind), acknowledging each as it takes
    it; ``taken`` is what it has taken, with when."""

    def __init__(self, clock: Callable[[], float], per_frame_s: float) -> None:
        super().__init__()
        self.clock = clock
        self.per_frame_s = per_frame_s
        self.queue: list[tuple[int, int, int]] = []
        self.taken: list[tuple[float, int]] = []  #: (when, left level)
        self._free_at = 0.0

    def _work(self) -> None:
        now = self.clock()
        while self.queue and max(self._free_at, 0.0) + self.per_frame_s <= now:
            self._free_at = max(self._free_at, 0.0) + self.per_frame_s
            seq, left, _ = self.queue.pop(0)
            self.taken.append((self._free_at, left))
            self._back += ack(seq)
        if not self.queue:
            self._free_at = max(self._free_at, now)

    def write(self, frame: bytes) -> int:
        self._work()
        got = decode(frame)
        assert got is not None
        self.queue.append(got)
        return len(frame)

    @property
    def in_waiting(self) -> int:
        self._work()
        return len(self._back)


@pytest.mark.parametrize("max_in_flight", [1, 4, 8])
def test_a_robot_slower_than_the_loop_gets_the_newest_command_a_few_frames_late(
    max_in_flight: int,
) -> None:
    """The loop sends at 500 Hz, the robot takes a frame every 3 ms: unbounded, the port's buffer
    would grow by a frame every 6 ms (1.7 s behind after 10 s). With the bound, what the robot
    takes is never older than ``max_in_flight`` + 1 of its frames, and every command it takes was
    the newest one when sent."""
    now = [0.0]
    port = _SlowRobotPort(lambda: now[0], 0.003)
    link = RobotLink(
        "slow",
        GEOMETRY,
        clock=lambda: now[0],
        opener=lambda *a, **k: port,
        max_in_flight=max_in_flight,
    )
    commanded: dict[int, float] = {}  # level -> when it was the loop's command
    for k in range(2000):  # 4 s at 500 Hz, each cycle a new command (its level is its number)
        commanded[k - 1000] = now[0]
        link.send_levels(k - 1000, 0)
        now[0] += 0.002
    assert link.fault() is None
    lags = [when - commanded[left] for when, left in port.taken]
    assert max(lags) <= (max_in_flight + 1) * 0.003 + 1e-9
    if max_in_flight > 1:  # one in flight idles the robot while its acknowledgement comes back
        assert len(port.taken) >= 0.95 * 4.0 / 0.003  # the robot was kept busy
    assert link.held == 2000 - link.sent > 0
    lefts = [left for _, left in port.taken]
    assert lefts == sorted(set(lefts))  # taken in the order sent, none twice


def test_unbounded_the_slow_robot_falls_seconds_behind() -> None:
    """The same robot and loop with a bound larger than the run: the queue the bound prevents."""
    now = [0.0]
    port = _SlowRobotPort(lambda: now[0], 0.003)
    link = RobotLink(
        "slow", GEOMETRY, clock=lambda: now[0], opener=lambda *a, **k: port, max_in_flight=255
    )
    sent_at: dict[int, float] = {}
    for k in range(2000):  # 4 s
        sent_at[k - 1000] = now[0]
        link.send_levels(k - 1000, 0)
        now[0] += 0.002
    lags = [when - sent_at[left] for when, left in port.taken]
    assert max(lags) > 0.5
