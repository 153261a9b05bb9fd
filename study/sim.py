"""``study sim``: one trial on the simulated lab, reported as text or JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from controller.metrics import TABLE1_ROWS, TrialMetrics
from devices.sim.profiles import PROFILES
from study.trial import CONDITIONS, TrialError, TrialResult, TrialSetup, parse_condition, run_trial


def simulate(
    condition: str,
    seed: int,
    profile: str,
    participant: int,
    out: Path | None = None,
    live: Any = None,
) -> tuple[TrialSetup, TrialResult]:
    """Validate the options and run the trial (recording it to ``out`` if given);
    :class:`TrialError` for bad options. ``live`` (a :class:`study.live.LiveView`): the trial
    runs in real time and its log also feeds the live view (to a temporary file without ``out``)."""
    parse_condition(condition)
    if seed < 0:
        raise TrialError(f"seed: must be >= 0, got {seed}")
    if participant < 1:
        raise TrialError(f"participant: must be >= 1, got {participant}")
    setup = TrialSetup(
        condition=condition.strip().upper(), seed=seed, participant=participant, profile=profile
    )
    if profile not in PROFILES:
        raise TrialError(f"profile: must be one of {', '.join(PROFILES)}, got {profile!r}")
    from study.record import record_trial

    if out is not None:  # its folders made, as compare's and export's are
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise TrialError(f"{out}: {out.parent} is a file, not a folder") from None
        except OSError as exc:
            raise TrialError(f"{out}: cannot create its folder ({exc.strerror})") from None
    if live is not None:
        options = {"wall_clock": True}
        if out is not None:
            return setup, record_trial(setup, out, trial_options=options, live=live)
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            return setup, record_trial(setup, Path(tmp) / "live.mcap", trial_options=options,
                                       live=live)  # fmt: skip
    if out is None:
        return setup, run_trial(setup)
    return setup, record_trial(setup, out)


def report(setup: TrialSetup, result: TrialResult) -> dict[str, Any]:
    """The JSON report: inputs and outcome; nothing that depends on the wall clock."""
    return {
        "condition": setup.condition,
        "seed": setup.seed,
        "participant": setup.participant,
        "profile": setup.profile,
        "course": {"name": setup.course.name, "sha256": setup.course.sha256},
        **result.summary(),
    }


def format_text(setup: TrialSetup, result: TrialResult) -> str:
    """Table 1-style text."""
    head = [
        f"condition {setup.condition}, seed {setup.seed}, synthetic participant "
        f"{setup.participant}, profile {setup.profile}, course {setup.course.name}",
        f"outcome: {result.outcome} ({result.reason}) at {result.time:.2f} s",
    ]
    if result.line2_time is not None:
        what = "gain degradation starts" if setup.degrade else "no degradation in this trial"
        head.append(f"line 2 crossed at {result.line2_time:.2f} s ({what})")
    sig = result.signals
    if "phi1_est" in sig and "phi2_est" in sig:
        from study.analysis.extract import turned_around_s

        turned = turned_around_s(sig["t"], sig["phi1_est"], sig["phi2_est"])
        if turned > 0.0:
            head.append(
                f"robot 1 turned around for {turned:.1f} s (more than 90 degrees off the camera "
                "robot's heading: the tracking control's other branch, docs/controller.md)"
            )
    cols: list[tuple[str, TrialMetrics]] = [("whole trial", result.metrics)]
    if result.metrics_degraded is not None:
        cols.append(("after line 2", result.metrics_degraded))
    lines = [*head, "", f"{'criterion':<18}" + "".join(f"{name:>14}" for name, _ in cols)]
    for label, key in TABLE1_ROWS:
        lines.append(f"{label:<18}" + "".join(f"{getattr(m, key):>14.6f}" for _, m in cols))
    return "\n".join(lines)


def to_json(data: dict[str, Any]) -> str:
    """Stable JSON text (sorted keys)."""
    return json.dumps(data, sort_keys=True)


__all__ = ["CONDITIONS", "format_text", "report", "simulate", "to_json"]
