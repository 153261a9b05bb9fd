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

_LAB = 'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\n'


def test_the_named_rigs_load() -> None:
    lab = load_rig()
    assert (lab.name, lab.kind, lab.profile, lab.participant) == (
        "sim-lab",
        "simulated",
        "lab",
        "synthetic",
    )
    assert load_rig("sim-ideal").profile == "ideal"
    # which of them a synthetic study (power analysis, the fidelity benchmark) can run on
    synthetic = {name: load_rig(name).synthetic_lab for name in ("sim-lab", "sim-ideal")}
    assert synthetic == {"sim-lab": True, "sim-ideal": True}
    assert not load_rig("sim-person").synthetic_lab
    assert not load_rig("lab-hardware").synthetic_lab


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
        (_LAB + "[lab.wheels]\ntrack = 0.3\n", "lab.wheels: unknown key"),
        (_LAB + "[lab.robot]\ngrip = 2\n", "lab.robot.grip: no such figure"),
        (_LAB + "[lab.robot]\ntraction_std = -0.01\n", "lab.robot.traction_std: must be >= 0"),
        (_LAB + "[lab.robot]\ntrack = 0\n", "lab.robot.track: must be > 0"),
        (_LAB + "[lab.robot]\ntraction_std = true\n", "lab.robot.traction_std: must be a number"),
        (
            _LAB + '[lab.robot]\ntraction_shape = "square"\n',
            "lab.robot.traction_shape: must be one of normal, uniform, got 'square'",
        ),
        (_LAB + "[lab.robot]\ntraction_shape = 1\n", "traction_shape: must be one of normal"),
        (_LAB + '[lab.robot]\ntrack = "wide"\n', "lab.robot.track: must be a number"),
        (_LAB + "[lab.mocap]\nrate_hz = 120.5\n", "lab.mocap.rate_hz: must be a whole number"),
        (_LAB + "lab = 3\n", "lab: must be tables"),
        (_LAB + "[lab]\nrobot = 3\n", "lab.robot: must be a table"),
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


def test_a_rig_changes_the_simulated_lab_and_its_logs_re_run_on_the_changed_lab(
    tmp_path: Path,
) -> None:
    """A simulated rig's ``[lab.robot]`` (and ``[lab.mocap]``, ``[lab.master]``) change the
    profile figure by figure. Each log names the changed lab, so it re-runs on it and verifies,
    a study calls it by its changes, and the same log claiming the plain lab does not verify."""
    from devices.sim.profiles import LAB, PROFILE_REVISION, PROFILES, lab_label, profile_named
    from study.analysis.extract import summarize_log
    from study.record import verify
    from tests.study.test_log import _alter_one_command

    rig_file = tmp_path / "servo.toml"
    rig_file.write_text(
        _LAB + "[lab.robot]\ntraction_std = 0\nspeed_error_std = 0.16\n[lab.mocap]\nrate_hz = 120\n"
    )
    rig = load_rig(rig_file)
    assert rig.profile == "lab+mocap.rate_hz=120+robot.speed_error_std=0.16+robot.traction_std=0.0"
    lab = profile_named(rig.profile)
    assert lab is not None
    assert (lab.robot.traction_std, lab.robot.speed_error_std, lab.mocap.rate_hz) == (0, 0.16, 120)
    assert lab.robot.track == LAB.robot.track  # the rest as the profile has it
    assert PROFILES["lab"] is LAB  # the built-in profile itself is left alone
    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    paper = load_protocol("paper")
    proto = dataclasses.replace(paper, conditions=paper.conditions[3:], tlx=False, survey=False)
    make_plan(data, "A", proto, seed=3)
    run_session(data, "A", proto, rig=rig)
    log = next((data / "A" / "H-V").glob("attempt-*.mcap"))
    meta = read_log(log, ["/events"]).metadata["trial"]
    assert meta["profile"] == rig.profile
    assert verify(log).ok
    label = f"lab revision {PROFILE_REVISION} with mocap.rate_hz=120, robot.speed_error_std=0.16, "
    assert summarize_log(log).meta["lab"] == label + "robot.traction_std=0.0"
    assert lab_label(rig.profile, PROFILE_REVISION) == label + "robot.traction_std=0.0"
    plain = tmp_path / "plain.mcap"  # the same log claiming the lab as built in
    _alter_one_command(log, plain, alter=False, meta={"profile": "lab"})
    assert not verify(plain).ok


def test_the_default_rigs_example_of_a_lab_of_your_own_loads_once_uncommented(
    tmp_path: Path,
) -> None:
    import re

    from study.protocol import find_file

    text = find_file("sim-lab", "rigs").read_text()
    assert "\n[lab." not in text  # the default rig is the built-in lab itself
    example = re.sub(r"(?m)^# (\[lab\.\w+\]|\w+ = )", r"\1", text)
    path = tmp_path / "mine.toml"
    path.write_text(example)
    rig = load_rig(path)
    assert rig.profile.startswith("lab+")
    assert "robot.wheel_radius=0.05" in rig.profile
    assert "mocap.latency=0.01" in rig.profile


def test_a_changed_lab_name_keeps_its_revision_and_refuses_what_no_profile_has() -> None:
    from devices.sim.profiles import (
        EARLIER_PROFILES,
        ProfileError,
        changed_name,
        profile_named,
        revised_name,
        revision_of,
    )

    name = changed_name("lab", {"robot": {"slip_std": 0.01, "pwm_levels": 256}})
    assert name == "lab+robot.pwm_levels=256+robot.slip_std=0.01"  # sorted, exact
    then = revised_name(name, 1)  # as a log of revision 1 names it, to re-run
    assert then == "lab@1+robot.pwm_levels=256+robot.slip_std=0.01"
    assert revision_of(then) == 1
    old = profile_named(then)
    assert old is not None
    assert old.robot.traction_shape == EARLIER_PROFILES[("lab", 1)].robot.traction_shape
    assert (old.robot.slip_std, old.robot.pwm_levels) == (0.01, 256)
    word = changed_name("lab", {"robot": {"traction_shape": "normal", "traction_std": 0.05}})
    assert word == "lab+robot.traction_shape=normal+robot.traction_std=0.05"  # a word as it is
    normal = profile_named(word)
    assert normal is not None
    assert (normal.robot.traction_shape, normal.robot.traction_std) == ("normal", 0.05)
    assert profile_named("lab+robot.traction_shape=square") is None
    # revision 1's lab, described as a change of today's: the same profile, figure for figure
    as_then = changed_name("lab", {"robot": {"traction_shape": "normal", "traction_std": 0.06}})
    assert profile_named(as_then) == EARLIER_PROFILES[("lab", 1)]
    # revision 2's lab: today's with the traction's std at 6 %
    assert profile_named(changed_name("lab", {"robot": {"traction_std": 0.06}})) == profile_named(
        "lab@2"
    )
    for x in (0.1 + 0.2, 1e16, 3e-7):  # every digit comes back, and no "+" of an exponent
        big = profile_named(changed_name("lab", {"robot": {"wheel_speed_limit": x}}))
        assert big is not None
        assert big.robot.wheel_speed_limit == x
    for bad in (
        "lab+robot.grip=1",
        "lab+robot.track=wide",
        "lab+robot.track",
        "moon+robot.track=1",
    ):
        assert profile_named(bad) is None
    with pytest.raises(ProfileError, match=r"mocap\.latency: must be >= 0"):
        changed_name("lab", {"mocap": {"latency": -0.001}})


def test_the_study_folders_readme_makes_a_pilot_protocol_a_mouse_can_run(tmp_path: Path) -> None:
    """``study init``'s README sent a person to ``--rig sim-person`` with the paper protocol,
    which the mouse cannot run (its H conditions need a force); the folder's pilot protocol (the
    built-in one, copied) can, and the README's command names it."""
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
    assert '`substitute = "pull"`' in readme
    pilot = load_protocol(str(folder / "protocols" / "pilot.toml"))  # the folder's own copy
    assert pilot.name == "pilot"
    check_rig_protocol(mouse, pilot)  # the mouse can run it


def test_study_check_names_every_real_device_that_does_not_open(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The real rig's devices open one after another; when one does not, the check opens each
    alone so that the experimenter sees every one that fails (here both robots' ports and the
    camera), not only the first, in one line per device, and nothing is left open."""
    import re
    import socket

    from study.protocol import PROTOCOLS

    text = (PROTOCOLS / "rigs" / "lab-hardware.toml").read_text()
    text = text.replace('ports = ["/dev/ttyUSB0", "/dev/ttyUSB1"]',
                        f'ports = ["{tmp_path}/robot1", "{tmp_path}/robot2"]')  # fmt: skip
    text = text.replace('input = "omega"', 'input = "mouse"')
    text = re.sub(r"\[master\]\n[^\n]*\n", "", text)
    text = re.sub(r"^source = 0 ", f'source = "{tmp_path}/none.avi" ', text, flags=re.M)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free port for VICON's stream
        s.bind(("", 0))
        port = s.getsockname()[1]
    text = text.replace("port = 51001", f"port = {port}")
    rig = tmp_path / "bench.toml"
    rig.write_text(text)
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # the participant's window, nobody sees
    r = run_study("check", "--rig", str(rig))
    assert r.returncode == 1
    lines = r.stdout.splitlines()
    assert [line[:12] for line in lines] == [
        "ok   screen ", "FAIL robot 1", "FAIL robot 2", "ok   mocap  ", "FAIL camera "
    ]  # fmt: skip
    assert lines[1].endswith(f"robot port {tmp_path}/robot1: cannot open ([Errno 2] could not "
                             f"open port {tmp_path}/robot1: [Errno 2] No such file or directory: "
                             f"'{tmp_path}/robot1')")  # fmt: skip
    assert lines[3] == "ok   mocap   opens (not exercised: another device does not)"
    assert lines[4] == f"FAIL camera  camera {tmp_path}/none.avi: no such device or video file"
    assert r.stderr.strip().startswith(f"error: rig bench: robot 1: robot port {tmp_path}/robot1")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # VICON's port was let go
        s.bind(("", port))
