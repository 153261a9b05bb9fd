"""Rig files: the simulated lab by default, clear errors for what is not built yet."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from study.logread import read_log
from study.protocol import load_protocol
from study.rig import RigError, load_rig
from study.session import run_session
from study.subjects import add_subject, make_plan
from tests.study.conftest import run_study


def test_the_named_rigs_load() -> None:
    lab = load_rig()
    assert (lab.name, lab.kind, lab.profile, lab.participant) == (
        "sim-lab",
        "simulated",
        "lab",
        "synthetic",
    )
    assert load_rig("sim-ideal").profile == "ideal"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "hardware"\nprofile = "lab"\nparticipant = "synthetic"\n', "hardware drivers"),
        ('kind = "robot"\nprofile = "lab"\nparticipant = "synthetic"\n', "kind: must be"),
        ('kind = "simulated"\nprofile = "moon"\nparticipant = "synthetic"\n', "profile: must be"),
        ('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\n', "operator station"),
        ('kind = "simulated"\nprofile = "lab"\nparticipant = "cat"\n', "participant: must be"),
        (
            'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\nspeed = 2\n',
            "unknown key 'speed'",
        ),
        ("kind = ", "not valid TOML"),
    ],
)
def test_a_bad_rig_file_names_its_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(RigError, match=message):
        load_rig(path)


def test_study_run_refuses_a_bad_rig_before_writing_anything(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    before = sorted(p.name for p in (data / "A").iterdir())
    rig = tmp_path / "person.toml"
    rig.write_text('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\n')
    r = run_study("run", "--subject", "A", "--data", str(data), "--rig", str(rig))
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1
    assert "operator station" in r.stderr
    assert sorted(p.name for p in (data / "A").iterdir()) == before  # not even the plan


def test_a_session_runs_on_the_rig_it_is_given(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    paper = load_protocol("paper")
    proto = dataclasses.replace(paper, conditions=paper.conditions[3:], tlx=False, survey=False)
    make_plan(data, "A", proto, seed=3)
    run_session(data, "A", proto, rig=load_rig("sim-ideal"))
    for log in (data / "A" / "H-V").glob("*.mcap"):
        assert read_log(log, ["/events"]).metadata["trial"]["profile"] == "ideal"
