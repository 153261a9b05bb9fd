"""Rig files: the simulated lab by default, the real rig's devices, a clear error naming the key
for every mistake."""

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


HARDWARE = """kind = "hardware"
participant = "person"
input = "omega"
[robots]
ports = ["/dev/ttyUSB0", "/dev/ttyUSB1"]
wheel_radius = 0.035
track = 0.22
wheel_speed_limit = 14
footprint_radius = 0.13
[mocap]
objects = ["robot1", "robot2"]
[camera]
source = "fpv.avi"
[object]
half_length = 0.15
half_width = 0.1
"""


def test_the_hardware_rig_loads_with_its_defaults(tmp_path: Path) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(HARDWARE)
    rig = load_rig(path)
    assert (rig.kind, rig.participant, rig.input, rig.omega) == (
        "hardware",
        "person",
        "omega",
        True,
    )
    hw = rig.hardware
    assert hw is not None
    assert hw.robots.ports == ("/dev/ttyUSB0", "/dev/ttyUSB1")
    assert (hw.robots.baud, hw.robots.ack_timeout_s, hw.robots.max_in_flight) == (57600, 0.1, 4)
    path.write_text(HARDWARE.replace("[mocap]", "max_in_flight = 12\n[mocap]"))
    hw12 = load_rig(path).hardware
    assert hw12 is not None
    assert hw12.robots.max_in_flight == 12
    path.write_text(HARDWARE)
    assert hw.robots.geometry.wheel_speed_limit == 14.0
    assert (hw.mocap.port, hw.mocap.rate_hz, hw.mocap.lost_after_s) == (51001, 240, 0.25)
    assert hw.camera.source == str(tmp_path / "fpv.avi")  # a file, relative to the rig file
    assert (hw.camera.rate_hz, hw.camera.jpeg_quality, hw.camera.loop) == (30, 80, False)
    assert rig.omega_sdk == "forcedimension_core.dhd"
    shipped = load_rig("lab-hardware")
    assert shipped.hardware is not None
    assert shipped.hardware.camera.source == 0  # the first webcam
    assert shipped.hardware.mocap.objects == ("robot1", "robot2")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('participant = "person"', 'participant = "synthetic"'), "the real rig needs a person"),
        (('input = "omega"', 'input = "pen"'), "input: must be one of omega, mouse"),
        (("[robots]", "[robot]"), "unknown key 'robot'"),
        (("[mocap]\nobjects", "[mocap]\nobject"), "mocap.object: unknown key"),
        (('objects = ["robot1", "robot2"]', 'objects = ["robot1"]'), "mocap.objects: must be two"),
        (('objects = ["robot1", "robot2"]', 'objects = ["r", "r"]'), "need different ones"),
        (("wheel_radius = 0.035", "wheel_radius = -1"), "robots.wheel_radius: must be positive"),
        (("wheel_radius = 0.035", 'wheel_radius = "big"'), "robots.wheel_radius: must be float"),
        (("track = 0.22\n", ""), "robots.track: missing"),
        (("track = 0.22\n", "track = 0.22\nmax_in_flight = 0\n"), "max_in_flight: must be pos"),
        (("[object]\nhalf_length = 0.15\nhalf_width = 0.1\n", ""), r"\[object\]: the section"),
        (("[camera]\n", "[camera]\njpeg_quality = 101\n"), "camera.jpeg_quality: must be 1-100"),
        (("[camera]\n", "[camera]\nloop = 1\n"), "camera.loop: must be bool"),
        (("[mocap]\n", "[mocap]\nport = 70000\n"), "mocap.port: must be a UDP port"),
        (("[mocap]\n", "[mocap]\nrate_hz = true\n"), "mocap.rate_hz: must be int"),
        (('input = "omega"', 'input = "mouse"\n[master]\nsdk = "x"'), "master: only"),
    ],
)
def test_a_bad_hardware_rig_names_its_key(
    tmp_path: Path, change: tuple[str, str], message: str
) -> None:
    assert change[0] in HARDWARE
    path = tmp_path / "rig.toml"
    path.write_text(HARDWARE.replace(*change))
    with pytest.raises(RigError, match=message):
        load_rig(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "hardware"\nprofile = "lab"\nparticipant = "person"\n', "unknown key 'profile'"),
        (
            'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\n[master]\nsdk = "x"\n',
            "master: only for the Omega 3",
        ),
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


def test_the_study_folders_readme_makes_a_pilot_protocol_a_mouse_can_run(tmp_path: Path) -> None:
    """``study init``'s README sent a person to ``--rig sim-person`` with the paper protocol,
    which the mouse cannot run (its H conditions need a force); its recipe makes one that can."""
    from study.init import init_study
    from study.rig import check_rig_protocol

    folder = tmp_path / "st"
    init_study(folder)
    readme = (folder / "README.md").read_text()
    assert "study run --subject P1 --rig sim-person --protocol pilot" in readme
    mouse = load_rig("sim-person")
    paper = folder / "protocols" / "paper.toml"
    with pytest.raises(RigError, match="need a haptic force"):
        check_rig_protocol(mouse, load_protocol(str(paper)))
    # the recipe, as the README words it: name = "pilot", and substitute = "pull" under [haptic]
    assert 'a copy of `paper.toml` with `name = "pilot"`' in readme
    assert '`substitute = "pull"`' in readme
    text = paper.read_text().replace('name = "paper"', 'name = "pilot"', 1)
    text = text.replace("[haptic]\n", '[haptic]\nsubstitute = "pull"\n', 1)
    (folder / "protocols" / "pilot.toml").write_text(text)
    pilot = load_protocol(str(folder / "protocols" / "pilot.toml"))
    assert pilot.name == "pilot"
    check_rig_protocol(mouse, pilot)  # the mouse can run it
