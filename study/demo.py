"""The main job's demonstrations.

``run_synthetic_study`` (``study demo``) runs a whole synthetic study on the simulated lab;
``run_demo`` (``study closed-loop``) is the controller alone on the exact kinematics with a
scripted command.

The closed-loop example: the seed's controller on the exact kinematics, scripted command.

Until the simulated lab exists this is the quickest way to see the controller work: a driver
holds the handle forward and weaves left and right, the tracking gain degrades at a chosen time
as at line 2 of the seed's course (Section 4.3), and the Table 1 metrics are reported for the
part before and after the degradation.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller import ControllerConfig, SymmetricGain, TrackingGains, gain_schedule
from controller.closed_loop import ClosedLoopResult, closed_loop, rest_pose
from controller.metrics import TABLE1_ROWS, TrialMetrics, grasp_distance_error, trial_metrics
from study.console import status_line
from study.interrupts import keep_lost_interrupts, quiet_stderr

#: Chosen example gains (1/s); the protocols of later issues hold the study's own values.
HIGH_GAIN = SymmetricGain(10.0, 0.0, 10.0)
LOW_GAIN = SymmetricGain(2.0, 0.0, 2.0)


@dataclass(frozen=True)
class DemoResult:
    """The run and its metrics before and after the gain degradation."""

    run: ClosedLoopResult
    degrade_at: float
    before: TrialMetrics
    after: TrialMetrics


def weaving_command(t: np.ndarray) -> np.ndarray:
    """Master positions (xh, yh) in m: forward at 5 cm, weaving +-2 cm with a 6 s period."""
    ramp = np.clip(t / 1.0, 0.0, 1.0)
    return np.column_stack([0.02 * np.sin(2 * math.pi * t / 6.0) * ramp, 0.05 * ramp])


MAX_SECONDS = 3600.0  #: the closed-loop example's longest run (its arrays grow with it)
MAX_KH = 1000.0  #: N/m, beyond any haptic gain a hand could feel (the study's are 10-100)


def run_demo(seconds: float = 30.0, degrade_at: float = 15.0, kh: float = 52.0) -> DemoResult:
    """Run the example; ValueError for a non-positive duration or a degradation outside it."""
    if not (math.isfinite(seconds) and 0 < seconds <= MAX_SECONDS):
        raise ValueError(f"seconds: must be in (0, {MAX_SECONDS:g}] s, got {seconds:g}")
    if not (math.isfinite(kh) and 0.0 <= kh <= MAX_KH):
        raise ValueError(f"kh: must be in [0, {MAX_KH:g}] N/m, got {kh:g}")
    if not (0.0 <= degrade_at < seconds):
        raise ValueError(f"degrade-at: must be in [0, {seconds}) s, got {degrade_at}")
    config = ControllerConfig()
    n = round(seconds / config.dt)
    t = np.arange(n) * config.dt

    def gains_at(time: float) -> TrackingGains:
        lam, ff = gain_schedule(time - degrade_at, HIGH_GAIN, LOW_GAIN)
        return TrackingGains(lam, ff, kh)

    run = closed_loop(rest_pose(L=config.L), weaving_command(t), gains_at, config)
    q = run.q[:-1]
    eL = grasp_distance_error(q[:, 0], q[:, 1], q[:, 3], q[:, 4], config.L)
    d = np.hypot(run.d[:, 0], run.d[:, 1])
    split = t >= degrade_at

    def metrics(mask: np.ndarray) -> TrialMetrics:
        return trial_metrics(eL[mask], run.ev[mask], run.ew[mask], d[mask])

    return DemoResult(run, degrade_at, metrics(~split), metrics(split))


def format_demo(result: DemoResult) -> str:
    """Table 1-style text for a demo run."""
    run = result.run
    dist = float(np.sum(np.hypot(np.diff(run.q[:, 3]), np.diff(run.q[:, 4]))))
    lines = [
        f"closed loop on the exact kinematics: {run.t.size * (run.t[1] - run.t[0]):.1f} s "
        f"at {1 / (run.t[1] - run.t[0]):.0f} Hz, camera robot drove {dist:.2f} m",
        f"gain degraded at {result.degrade_at:.1f} s (Lambda_HG -> Lambda_LG within 1.5 s)",
        "",
        f"{'criterion':<18}{'Lambda_HG':>12}{'Lambda_LG':>12}",
    ]
    for label, key in TABLE1_ROWS:
        lines.append(
            f"{label:<18}{getattr(result.before, key):>12.6f}{getattr(result.after, key):>12.6f}"
        )
    return "\n".join(lines)


class DemoError(RuntimeError):
    """A synthetic session that could not run (its message says why)."""


def _stop_handler(in_session: list[bool]) -> Callable[[int, object], None]:
    """A session worker's handler of SIGTERM and SIGINT: from now on it prints nothing
    (:func:`study.interrupts.quiet_stderr`: the main process says the command stopped), and it
    interrupts the session it runs (``in_session[0]``), or ends the worker between sessions."""

    def handler(signum: int, frame: object) -> None:
        quiet_stderr()
        if in_session[0]:
            raise KeyboardInterrupt
        os._exit(130)

    return handler


def _worker(
    jobs: list[tuple[str, str, str, str]], taken: Any, done: Any, failed: Any, why: Any
) -> None:
    """A session worker (forked with SIGTERM and SIGINT blocked): takes the next session while
    there is one. SIGTERM or Ctrl-C interrupts the session it runs, which finishes its log and
    records the attempt as interrupted; between sessions the worker just ends. Never a
    traceback: the main process says it once."""
    import signal

    in_session = [False]
    handler = _stop_handler(in_session)
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    keep_lost_interrupts(signal.SIGINT)  # one raised in numba's compiler is sent again
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGINT})
    from study.protocol import load_protocol
    from study.rig import load_rig
    from study.session import run_session

    while True:
        with taken.get_lock():
            k = taken.value
            taken.value += 1
        if k >= len(jobs):
            return
        data, subject, protocol_path, rig_path = jobs[k]
        in_session[0] = True
        try:
            run_session(Path(data), subject, load_protocol(protocol_path), rig=load_rig(rig_path))
        except KeyboardInterrupt:
            os._exit(130)
        except Exception as exc:  # a session that cannot run: said once, by the main process
            text = str(exc).encode()[:1000]
            with failed.get_lock():
                failed.value = k + 1
                why[: len(text)] = text
            os._exit(1)
        in_session[0] = False
        with done.get_lock():
            done.value += 1


def _run_workers(
    jobs: list[tuple[str, str, str, str]], n: int, progress: Any, grace_s: float = 1.5
) -> None:
    """Run the sessions on ``n`` forked workers, calling ``progress(done)`` as they finish. On
    Ctrl-C or SIGTERM (KeyboardInterrupt here) every worker is told to stop and given
    ``grace_s`` to finish its log, then killed: the command ends within about 2 s."""
    import signal
    import time
    from multiprocessing import get_context

    ctx = get_context("fork")
    taken, done = ctx.Value("i", 0), ctx.Value("i", 0)
    failed, why = ctx.Value("i", 0), ctx.Array("c", 1001)
    stop = {signal.SIGTERM, signal.SIGINT}
    signal.pthread_sigmask(signal.SIG_BLOCK, stop)  # a signal now waits until handlers are set
    try:
        procs = [
            ctx.Process(target=_worker, args=(jobs, taken, done, failed, why)) for _ in range(n)
        ]
        for p in procs:
            p.start()
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)
    try:
        seen = 0
        while any(p.is_alive() for p in procs):
            time.sleep(0.05)
            if done.value != seen:
                seen = done.value
                progress(seen)
        if done.value != seen:
            progress(done.value)
        if failed.value:
            subject = jobs[failed.value - 1][1]
            message = bytes(why[:]).split(b"\0", 1)[0].decode(errors="replace")
            raise DemoError(f"{subject}: {message}")
    except BaseException:
        for p in procs:
            if p.is_alive() and p.pid is not None:
                with contextlib.suppress(OSError):
                    os.kill(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            p.join(max(0.0, deadline - time.monotonic()))
        for p in procs:
            if p.is_alive():
                p.kill()
                p.join(1.0)
        raise


def run_synthetic_study(
    data: Path, protocol: Any, subjects: int, seed: int, jobs: int, rig: Any = None
) -> list[str]:
    """Register S01..Snn (synthetic consent), plan and run every session, with a progress bar on
    stderr; returns a summary. Re-running resumes: finished sessions are left as they are."""
    from study.subjects import add_subject, derived_seeds, load_plan, make_plan, status
    from study.subjects import subjects as registered

    ids = [f"S{i + 1:02d}" for i in range(subjects)]
    known = set(registered(data))
    # a folder holding another seed's study (or subjects planned by hand) is not resumed as this
    # one: its plans would be kept and the study said to be this seed's
    for i, sid in enumerate(ids):
        if sid in known and (data / sid / "plan.json").exists():
            plan = load_plan(data, sid)
            if plan.trial_seeds != tuple(derived_seeds(seed * 1000 + i, len(plan.trial_seeds))):
                then = plan.order_seed
                made = (
                    f"made with --seed {then // 1000}"
                    if then is not None and then % 1000 == i
                    else "not planned by study demo"
                )
                raise DemoError(
                    f"{data}: {sid}'s plan is not this demo's (--seed {seed}; it was {made}): "
                    "give another --data for this seed, or its own seed to resume it"
                )
    for i, sid in enumerate(ids):
        if sid not in known:
            add_subject(data, sid, consent_given=True, form_version="synthetic", synthetic=True)
        make_plan(data, sid, protocol, seed=seed * 1000 + i)
    path = str(protocol.path) if protocol.path is not None else protocol.name
    rig_path = str(rig.path) if rig is not None else "sim-lab"
    done = 0

    on_terminal = sys.stderr.isatty()  # a bar only where it redraws; a log file gets none

    def bar() -> None:
        if not on_terminal:
            return
        width = 28
        filled = width * done // len(ids)
        text = (
            f"synthetic study [{'#' * filled}{'.' * (width - filled)}] {done}/{len(ids)} sessions"
        )
        sys.stderr.write(status_line(text))
        sys.stderr.flush()

    bar()
    jobs_list = [(str(data), sid, path, rig_path) for sid in ids]

    def progress(n: int) -> None:
        nonlocal done
        done = n
        bar()

    try:
        _run_workers(jobs_list, max(1, min(jobs, len(ids))), progress)
    finally:
        if on_terminal:
            sys.stderr.write("\n")  # the bar's line ends; what follows gets a line of its own
    return [
        *status(data),
        f"{len(ids)} synthetic sessions in {data}",
    ]
