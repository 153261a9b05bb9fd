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
        ('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\n', "input: must be one of"),
        (
            'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\ninput = "mouse"\n',
            "input: only for a person",
        ),
        (
            'kind = "simulated"\nprofile = "lab"\nparticipant = "person"\ninput = "mouse"\n'
            'script = "nowhere.json"\n',
            "script: cannot read",
        ),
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


@pytest.mark.parametrize(
    ("rig_text", "message"),
    [
        ('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\n', "input: must be"),
        # the paper's H conditions on a mouse, which cannot display a force, with no substitute
        (
            'kind = "simulated"\nprofile = "lab"\nparticipant = "person"\ninput = "mouse"\n',
            "H/NV, H/V need a haptic force, which the rig's input 'mouse' cannot display",
        ),
    ],
)
def test_study_run_refuses_a_rig_it_cannot_run_before_writing_anything(
    tmp_path: Path, rig_text: str, message: str
) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    before = sorted(p.name for p in (data / "A").iterdir())
    rig = tmp_path / "person.toml"
    rig.write_text(rig_text)
    r = run_study("run", "--subject", "A", "--data", str(data), "--rig", str(rig))
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1
    assert message in r.stderr
    assert sorted(p.name for p in (data / "A").iterdir()) == before  # not even the plan


def test_a_substitute_must_suit_the_input(tmp_path: Path) -> None:
    from study.rig import check_rig_protocol

    paper = load_protocol("paper")
    rig = tmp_path / "person.toml"
    rig.write_text('kind = "simulated"\nprofile = "lab"\nparticipant = "person"\ninput = "mouse"\n')
    mouse = load_rig(rig)
    with pytest.raises(RigError, match="substitute 'rumble' needs gamepad"):
        check_rig_protocol(mouse, dataclasses.replace(paper, haptic_substitute="rumble"))
    check_rig_protocol(mouse, dataclasses.replace(paper, haptic_substitute="pull"))
    no_h = dataclasses.replace(paper, conditions=(paper.conditions[0], paper.conditions[2]))
    check_rig_protocol(mouse, no_h)  # NH conditions need no force


def test_a_session_runs_on_the_rig_it_is_given(tmp_path: Path) -> None:
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    paper = load_protocol("paper")
    proto = dataclasses.replace(paper, conditions=paper.conditions[3:], tlx=False, survey=False)
    make_plan(data, "A", proto, seed=3)
    run_session(data, "A", proto, rig=load_rig("sim-ideal"))
    for log in (data / "A" / "H-V").glob("*.mcap"):
        assert read_log(log, ["/events"]).metadata["trial"]["profile"] == "ideal"
