"""The synthetic participant's styles, each checked on whole trials against the same participant
without it (same seeds): a driver that lets a mismatch stand corrects less, a cautious one slows
down for what it finds difficult, and no hand goes past the workspace's edge."""

from __future__ import annotations

import dataclasses

import numpy as np

from devices.sim.participant import ParticipantParams
from devices.sim.profiles import PROFILES
from study.trial import TrialSetup, participant_params, run_trial


def _run(condition: str, seconds: float = 30.0, **params: float):  # type: ignore[no-untyped-def]
    base = dataclasses.replace(
        participant_params(3, 2), lapse_rate=0.0, caution=0.0, cue_threshold=0.0,
        force_threshold=0.0,
    )  # fmt: skip
    p = dataclasses.replace(base, **params)
    return run_trial(
        TrialSetup(condition=condition, seed=3, participant=2, participant_params=p,
                   time_limit=seconds)
    )  # fmt: skip


def test_a_driver_who_lets_the_mismatch_stand_corrects_less() -> None:
    follower = _run("NH/V")
    aggressive = _run("NH/V", cue_threshold=0.03)
    assert aggressive.metrics.d_rms > 1.5 * follower.metrics.d_rms
    felt = _run("H/NV")
    stubborn = _run("H/NV", force_threshold=1.5)
    assert stubborn.metrics.d_rms > felt.metrics.d_rms


def test_a_cautious_driver_slows_down_where_the_robots_do_not_follow() -> None:
    speeds = [np.mean(_run("NH/NV", seconds=40.0, caution=c).signals["yh"]) for c in (0, 2, 5)]
    assert speeds[2] < speeds[1] < 0.98 * speeds[0]  # the more cautious, the slower
    assert ParticipantParams.caution == 0.0  # the default keeps the driver of before


def test_no_hand_goes_past_the_workspace_edge() -> None:
    r = _run("NH/NV", seconds=40.0, k_int=6.0, k_near=6.0)  # a driver that winds up hard
    reach = np.hypot(r.signals["xh"], r.signals["yh"])
    edge = PROFILES["lab"].master.workspace_radius
    assert reach.max() < edge + 0.002  # the hand stops at what it feels as the edge
    assert reach.max() > 0.8 * edge  # and this driver does push to it
