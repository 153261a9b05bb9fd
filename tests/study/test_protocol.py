"""Protocol files: the seed's two experiments as data, and validation by path."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from controller.step import ControllerConfig
from study.protocol import (
    PROTOCOLS,
    ProtocolError,
    builtin_names,
    find_file,
    load_protocol,
    parse_protocol,
)

PAPER = (PROTOCOLS / "paper.toml").read_text()


def test_paper_is_section_4_3() -> None:
    p = load_protocol("paper")
    assert [c.name for c in p.conditions] == ["NH/NV", "H/NV", "NH/V", "H/V"]
    assert [(c.haptic, c.visual) for c in p.conditions] == [
        (False, False),
        (True, False),
        (False, True),
        (True, True),
    ]
    assert p.order_policy == "random"
    assert (p.haptic_policy, p.haptic_min_gain) == ("subject-chooses", 42.0)
    assert p.time_limit_s == 100.0
    assert p.ultimate_failure_after == 5
    assert p.redo_failures
    assert p.degrade_at_line2
    assert p.window_s == 1.5
    assert p.tlx
    assert p.survey
    assert p.performance_index == "20-per-failure"
    assert p.course.name == "s-corridor"
    assert len(p.sha256) == 64


def test_performance_is_section_4_2() -> None:
    p = load_protocol(PROTOCOLS / "performance.toml")
    assert (p.haptic_policy, p.haptic_gain) == ("fixed", 52.0)
    assert not p.degrade_at_line2
    assert p.order_policy == "latin-square"
    # the paper protocol's speeds per metre of the handle, in the handle's own metres
    c, paper = p.controller, load_protocol(PROTOCOLS / "paper.toml").controller
    assert c.command_scale == 1.0
    assert c.eta1 == paper.eta1 * paper.command_scale
    assert c.eta2 == paper.eta2 * paper.command_scale
    assert c.rate_filter == paper.rate_filter == 0.05


def test_a_protocol_sets_the_command_space() -> None:
    """[command] scale, eta1, eta2 (eq 15) reach the controller of every trial; without the
    table (or a key), the values the synthetic participants are calibrated for."""
    import re

    from study.session import _setup

    paper = parse_protocol(PAPER, PROTOCOLS).controller
    assert (paper.command_scale, paper.eta1, paper.eta2) == (2.5, 1.6, 1.2)
    assert paper.rate_filter == 0.05
    bare = re.sub(r"\[command\].*?\n\n(?=\[trial\])", "", PAPER, flags=re.S)
    assert "[command]" not in bare
    from study.trial import BUILT_IN, CALIBRATED, TrialSetup

    # without [command] and [grasp]: the calibrated command space, eq 14's quadratic potential
    assert parse_protocol(bare, PROTOCOLS).controller == CALIBRATED
    assert CALIBRATED.grasp_stiffening == 0.0
    assert paper == BUILT_IN
    assert dataclasses.replace(BUILT_IN, grasp_stiffening=0.0) == CALIBRATED
    assert TrialSetup(condition="H/V").controller == paper  # what study sim runs
    assert load_protocol("pilot").controller == paper
    assert ControllerConfig() != CALIBRATED  # the controller's own defaults are its own
    text = bare.replace("[trial]", "[command]\neta1 = 3.5\neta2 = 2.5\n\n[trial]", 1)
    p = parse_protocol(text, PROTOCOLS)
    assert (p.controller.eta1, p.controller.eta2, p.controller.command_scale) == (3.5, 2.5, 2.5)
    setup = _setup(p, "H/V", 1, "lab", None, 52.0, True, 100.0)
    assert setup.controller == p.controller
    plain = bare.replace("[trial]", "[command]\nrate_filter_s = 0\n\n[trial]", 1)
    assert parse_protocol(plain, PROTOCOLS).controller.rate_filter == 0.0  # plain differences
    with pytest.raises(ProtocolError, match="command: must be a table"):
        parse_protocol("command = 3\n" + bare, PROTOCOLS)
    # [grasp]: eq 14's weight on the camera's centring (1, as printed, without it)
    assert paper.centring_gain == 1.0
    weighted = bare.replace("[trial]", "[grasp]\ncentring_gain = 1.5\n\n[trial]", 1)
    assert parse_protocol(weighted, PROTOCOLS).controller.centring_gain == 1.5
    # [grasp]: eq 14's stiffened potential (the built-in protocols' beta 2 and 5 cm; without the
    # keys, or with stiffening 0, the quadratic one, as printed)
    assert (paper.grasp_stiffening, paper.grasp_stiffening_length) == (2.0, 0.05)
    performance = load_protocol("performance").controller
    assert (performance.grasp_stiffening, performance.grasp_stiffening_length) == (2.0, 0.05)
    assert "[grasp]" in PAPER
    assert "[grasp]" not in bare
    quadratic = bare.replace("[trial]", "[grasp]\nstiffening = 0\n\n[trial]", 1)
    assert parse_protocol(quadratic, PROTOCOLS).controller.grasp_stiffening == 0.0
    longer = bare.replace("[trial]", "[grasp]\nstiffening_length_m = 0.08\n\n[trial]", 1)
    assert parse_protocol(longer, PROTOCOLS).controller.grasp_stiffening_length == 0.08
    with pytest.raises(ProtocolError, match="grasp: must be a table"):
        parse_protocol("grasp = 3\n" + bare, PROTOCOLS)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'name = "H/V"\nhaptic = true\nvisual = true',
            'name = "H/V"\nhaptic = true\nvisual = true\nhaptic_gain = 30.0',
            r"conditions\[3\].haptic_gain: must be >= 42 N/m",
        ),
        (
            'name = "NH/V"\nhaptic = false\nvisual = true',
            'name = "NH/V"\nhaptic = false\nvisual = true\nhaptic_gain = 50.0',
            r"conditions\[2\].haptic_gain: only a haptic condition",
        ),
        ('name = "NH/V"', 'name = "X/V"', r"conditions\[2\].name: must be one of"),
        ('name = "NH/V"', 'name = "H/NV"', r"conditions\[2\].name: H/NV appears twice"),
        ('primary = "d_rms"', 'primary = "happiness"', r"analysis.primary: must be one of"),
        ('test = "anova_2x2"', 'test = "t-test"', r"analysis.test: must be one of anova_2x2"),
        ("alpha = 0.05", "alpha = 0", r"analysis.alpha: must be > 0"),
        ("alpha = 0.05", "alpha = 0.9", r"analysis.alpha: must be <= 0.5"),
        ("min_gain = 42.0", "min_gain = -1", r"haptic.min_gain: must be >= 0 N/m"),
        (
            'policy = "random"',
            'policy = "alphabetical"',
            r"order.policy: must be one of random, latin-square",
        ),
        ("time_limit_s = 100.0", "time_limit_s = 'long'", r"trial.time_limit_s: must be a number"),
        (
            "ultimate_failure_after = 5",
            "ultimate_failure_after = 0",
            r"trial.ultimate_failure_after: must be a whole number",
        ),
        (
            "high = [4.5, 0.0, 4.5]",
            "high = [1.0, 5.0, 1.0]",
            r"gains.high: must be symmetric positive definite",
        ),
        ("tlx = true", "tlx = 1", r"forms.tlx: must be true or false"),
        (
            'course = "courses/s-corridor.toml"',
            'course = "courses/none.toml"',
            r"course: .*cannot read",
        ),
        (
            "[trial]",
            "[trail]",
            r"trail: unknown key \(known: analysis, command, conditions, course",
        ),
        ("window_s = 1.5", "window_secs = 1.5", r"gains.window_secs: unknown key"),
        ("tlx = true", "tlx = true\ntxl = true", r"forms.txl: unknown key"),
        ('name = "NH/V"', 'name = "NH/V"\nhaptc = false', r"conditions\[2\].haptc: unknown key"),
        (
            "high = [4.5, 0.0, 4.5]",
            "high = [true, false, true]",
            r"gains.high: must be \[l11, l12, l22\] in 1/s, got \[True, False, True\]",
        ),
        ("high = [4.5, 0.0, 4.5]", "high = [1e300, 0.0, 1e300]", r"gains.high: entries must"),
        ("window_s = 1.5", "window_s = 0.0", r"gains.window_s: must be > 0 s, got 0"),
        ("window_s = 1.5", "window_s = 1e9", r"gains.window_s: must be <= 60 s"),
        ("time_limit_s = 100.0", "time_limit_s = 1e12", r"trial.time_limit_s: must be <= 3600 s"),
        ("default_gain = 52.0", "default_gain = 1e6", r"haptic.default_gain: must be <= 1000"),
        ("synthetic_s = 20.0", "synthetic_s = true", r"practice.synthetic_s: must be a number"),
        ("eta2 = 1.2", "eta2 = 0", r"command.eta2: must be > 0 \(rad/s\)/m"),
        ("eta2 = 1.2", "eta3 = 1", r"command.eta3: unknown key"),
        ("scale = 2.5", "scale = -2", r"command.scale: must be > 0 command metres"),
        ("rate_filter_s = 0.05", "rate_filter_s = -1", r"command.rate_filter_s: must be >= 0 s"),
        ("rate_filter_s = 0.05", "rate_filter_s = 5", r"command.rate_filter_s: must be <= 1 s"),
        ("stiffening =", "centring_gain = 0\nstiffening =", r"grasp.centring_gain: must be > 0"),
        ("stiffening =", "centring = 2\nstiffening =", r"grasp.centring: unknown key"),
        ("stiffening = 2.0", "stiffening = -1", r"grasp.stiffening: must be >= 0, got -1"),
        ("stiffening = 2.0", "stiffening = true", r"grasp.stiffening: must be a number"),
        ("stiffening_length_m = 0.05", "stiffening_length_m = 0", r"_length_m: must be > 0 m"),
        ("stiffening_length_m = 0.05", "stiffening_length_m = 2", r"_length_m: must be <= 1 m"),
    ],
)
def test_bad_protocols_name_the_entry(old: str, new: str, message: str) -> None:
    assert old in PAPER
    with pytest.raises(ProtocolError, match=message):
        parse_protocol(PAPER.replace(old, new, 1), PROTOCOLS)


def test_the_pilot_is_the_paper_protocol_with_a_substitute_for_the_force() -> None:
    """The built-in pilot (a person on the simulated lab with a mouse, a gamepad or the keys,
    none of which pushes back) is paper.toml line for line but for its header, name,
    description and the substitute: a change to the paper protocol must be made to both."""
    paper = (PROTOCOLS / "paper.toml").read_text().splitlines()
    pilot = (PROTOCOLS / "pilot.toml").read_text().splitlines()

    def body(lines: list[str]) -> list[str]:
        start = next(i for i, line in enumerate(lines) if line.startswith("name = "))
        return [
            line for line in lines[start:]
            if not line.startswith(("name = ", "description = ", "substitute = "))
        ]  # fmt: skip

    assert body(pilot) == body(paper)
    a, b = load_protocol("paper"), load_protocol("pilot")
    assert (a.haptic_substitute, b.haptic_substitute) == (None, "pull")
    assert b.name == "pilot"
    own = {"name", "description", "path", "source_text", "sha256", "haptic_substitute"}
    same = {f.name for f in dataclasses.fields(a)} - own
    assert {k: getattr(b, k) for k in same} == {k: getattr(a, k) for k in same}


def test_missing_protocol_file(tmp_path: Path) -> None:
    with pytest.raises(ProtocolError, match=r"nope.toml: no such file, nor a built-in protocol"):
        load_protocol(tmp_path / "nope.toml")
    with pytest.raises(ProtocolError, match=r"^nope: .*\(paper, performance, pilot\)$"):
        load_protocol("nope")


def test_a_reference_is_a_path_first_then_a_study_folders_name_then_a_built_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert find_file("paper") == PROTOCOLS / "paper.toml"  # nothing here: the built-in
    assert find_file("sim-lab", "rigs") == PROTOCOLS / "rigs" / "sim-lab.toml"
    (tmp_path / "protocols" / "courses").mkdir(parents=True)
    (tmp_path / "protocols" / "courses" / "s-corridor.toml").write_text(
        (PROTOCOLS / "courses" / "s-corridor.toml").read_text()
    )
    edited = PAPER.replace('name = "', 'name = "edited ', 1)
    (tmp_path / "protocols" / "paper.toml").write_text(edited)
    assert find_file("paper") == Path("protocols") / "paper.toml"  # the study folder's copy
    assert load_protocol("paper").name.startswith("edited ")
    assert load_protocol("performance").path == PROTOCOLS / "performance.toml"
    course = PROTOCOLS / "courses" / "s-corridor.toml"
    a_file = PAPER.replace('name = "', 'name = "a file ', 1)
    (tmp_path / "paper").write_text(a_file.replace('"courses/s-corridor.toml"', f'"{course}"'))
    assert load_protocol("paper").name.startswith("a file ")  # a path wins over a name
    assert builtin_names() == ["paper", "performance", "pilot"]
    assert "sim-lab" in builtin_names("rigs")
