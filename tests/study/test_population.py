"""The synthetic participant pool as a file: the default draws the participants the code drew
before the file existed, a protocol names its own pool, bad files are one clear line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices.sim.participant import ParticipantParams
from study.population import (
    FIELDS,
    PopulationError,
    default_population,
    load_population,
    parse_population,
)
from study.protocol import PROTOCOLS, ProtocolError, load_protocol
from tests.study.conftest import run_study


def _draw_as_before(rng: np.random.Generator) -> ParticipantParams:
    """ParticipantParams.draw as it was written in code before the population file (a7016ae),
    kept here as the reference the default file must reproduce."""
    skill = float(np.exp(rng.normal(0.0, 0.15)))
    return ParticipantParams(
        reaction_delay=float(np.clip(rng.normal(0.20, 0.03), 0.12, 0.30)),
        preferred_speed=float(rng.uniform(0.13, 0.20)),
        near_distance=float(rng.uniform(0.30, 0.45)),
        far_distance=float(rng.uniform(1.2, 1.8)),
        k_far=1.2 * skill,
        k_near=2.0 * skill,
        k_int=1.5 * skill,
        bend_slowdown=float(rng.uniform(0.2, 0.5)),
        motor_noise=float(rng.uniform(0.0005, 0.002)),
        hand_stiffness=float(rng.uniform(150.0, 400.0)),
        hand_damping=float(rng.uniform(4.0, 10.0)),
        haptic_yield=float(rng.uniform(0.2, 0.8)),
        visual_compliance=float(rng.uniform(1.0, 4.0)),
        lapse_rate=float(rng.uniform(0.7, 2.5)),
        lapse_duration=float(rng.uniform(1.5, 3.0)),
    )


#: The first pool (the default file as it was written, with the parameters added since fixed at
#: their defaults): tests/data/population-first.toml.
FIRST = Path(__file__).parents[1] / "data" / "population-first.toml"


def test_the_first_pool_draws_exactly_the_participants_of_before() -> None:
    """The pool machinery reproduces the participants the code drew before the file existed."""
    pop = load_population(FIRST)
    assert pop.name == "first"
    for seed in range(300):
        assert pop.draw(np.random.default_rng([seed, 2, 0])) == _draw_as_before(
            np.random.default_rng([seed, 2, 0])
        )
    assert load_protocol("paper").population.sha256 == default_population().sha256


def _pool_text(**changes: str) -> str:
    """The default file with some parameters' entries replaced (TOML inline tables)."""
    lines = (PROTOCOLS / "populations" / "default.toml").read_text().splitlines()
    out = []
    for line in lines:
        key = line.split("=", 1)[0].strip()
        out.append(f"{key} = {changes.pop(key)}" if key in changes else line)
    assert not changes, changes
    return "\n".join(out) + "\n"


def test_a_protocol_names_its_own_pool(tmp_path: Path) -> None:
    pool = tmp_path / "populations" / "slow.toml"
    pool.parent.mkdir()
    pool.write_text(
        _pool_text(
            preferred_speed='{ distribution = "fixed", value = 0.09 }',
            lapse_rate='{ distribution = "fixed", value = 0.0 }',
        ).replace('name = "default"', 'name = "slow-lab"')
    )
    (tmp_path / "courses").mkdir()
    course = PROTOCOLS / "courses" / "s-corridor.toml"
    (tmp_path / "courses" / "s-corridor.toml").write_text(course.read_text())
    text = (PROTOCOLS / "paper.toml").read_text()
    text += '\n[participants]\npopulation = "populations/default.toml"\n'
    proto_file = tmp_path / "mine.toml"
    short = (  # a short session: 3 s attempts, 1 s of practice, one failure ends a condition
        text.replace("populations/default.toml", "populations/slow.toml")
        .replace("time_limit_s = 100.0", "time_limit_s = 3.0")
        .replace("synthetic_s = 20.0", "synthetic_s = 1.0")
        .replace("ultimate_failure_after = 5", "ultimate_failure_after = 1")
    )
    proto_file.write_text(short)
    proto = load_protocol(str(proto_file))
    assert proto.population.name == "slow-lab"
    people = [proto.population.draw(np.random.default_rng([s, 99])) for s in range(20)]
    assert {p.preferred_speed for p in people} == {0.09}
    assert {p.lapse_rate for p in people} == {0.0}
    assert len({p.reaction_delay for p in people}) == 20  # the rest still spread
    # a whole session draws its synthetic participant from it
    from study.session import run_session
    from study.subjects import add_subject, load_plan

    data = tmp_path / "data"
    add_subject(data, "A", consent_given=True, form_version="v1")
    run_session(data, "A", proto)
    import json

    from study.logread import read_log

    assert load_plan(data, "A").order
    for log in sorted((data / "A").glob("*/*.mcap")):
        params = json.loads(read_log(log, []).metadata["trial"]["participant_params"])
        assert params["preferred_speed"] == 0.09, log


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"k_far": '{ distribution = "gaussian", mean = 1 }'}, "parameters.k_far.distribution"),
        ({"k_far": '{ distribution = "uniform", low = 2.0, high = 1.0 }'}, "low must not exceed"),
        ({"k_far": '{ distribution = "uniform", low = 1.0 }'}, "parameters.k_far.high: missing"),
        ({"k_far": '{ distribution = "uniform", low = 1.0, high = "x" }'}, "finite number"),
        ({"k_far": '{ distribution = "normal", mean = 1.0, sd = -1.0 }'}, "sd: must be >= 0"),
        ({"k_far": '{ distribution = "fixed", value = 1.0, spread = 2 }'}, "unknown key 'spread'"),
    ],
)
def test_bad_entries_are_named(changes: dict[str, str], message: str) -> None:
    with pytest.raises(PopulationError, match=message):
        parse_population(_pool_text(**changes))


def test_missing_and_unknown_parameters_and_bad_toml(tmp_path: Path) -> None:
    text = _pool_text()
    without = "\n".join(ln for ln in text.splitlines() if not ln.startswith("k_int"))
    with pytest.raises(PopulationError, match=r"parameters\.k_int: missing"):
        parse_population(without)
    with pytest.raises(
        PopulationError, match=r"parameters\.wisdom: not a parameter of the synthetic participant"
    ):
        parse_population(text + 'wisdom = { distribution = "fixed", value = 1.0 }\n')
    with pytest.raises(PopulationError, match="not valid TOML"):
        parse_population("name = ")
    with pytest.raises(PopulationError, match="cannot read"):
        load_population(tmp_path / "nope.toml")
    # through a protocol and the command line: one line, a non-zero exit, nothing written
    bad = tmp_path / "bad.toml"
    bad.write_text(without)
    proto = tmp_path / "p.toml"
    proto.write_text(
        (PROTOCOLS / "paper.toml")
        .read_text()
        .replace('"courses/s-corridor.toml"', f'"{PROTOCOLS / "courses" / "s-corridor.toml"}"')
        + f'\n[participants]\npopulation = "{bad}"\n'
    )
    with pytest.raises(ProtocolError, match=r"participants\.population: .*k_int: missing"):
        load_protocol(str(proto))
    r = run_study("demo", "--protocol", str(proto), "--data", str(tmp_path / "d"),
                  "--reports", str(tmp_path / "r"), timeout=60)  # fmt: skip
    assert r.returncode != 0
    assert r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr
    assert "k_int: missing" in r.stderr
    assert not (tmp_path / "d").exists()


@given(
    low=st.floats(-10, 10),
    width=st.floats(0, 10),
    mean=st.floats(-10, 10),
    sd=st.floats(0, 5),
    scale=st.floats(-5, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_draws_keep_to_their_distributions(
    low: float, width: float, mean: float, sd: float, scale: float, seed: int
) -> None:
    high = low + width
    pop = parse_population(
        _pool_text(
            preferred_speed=f'{{ distribution = "uniform", low = {low!r}, high = {high!r} }}',
            reaction_delay=(
                f'{{ distribution = "normal", mean = {mean!r}, sd = {sd!r}, '
                f"min = {low!r}, max = {high!r} }}"
            ),
            k_far=f'{{ distribution = "skill", scale = {scale!r} }}',
            lapse_rate='{ distribution = "fixed", value = 0.5 }',
        )
    )
    p = pop.draw(np.random.default_rng(seed))
    assert low <= p.preferred_speed <= high
    assert low <= p.reaction_delay <= high
    assert p.lapse_rate == 0.5
    # the skill factor is shared: k_far / k_near is scale / k_near's scale for every participant
    near = default_population().parameters["k_near"].args["scale"]
    assert math.isclose(p.k_far * near, scale * p.k_near, rel_tol=1e-12, abs_tol=1e-300)
    assert set(FIELDS) == set(p.as_dict())
