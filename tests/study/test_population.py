"""The synthetic participant pool as a file: the default draws the participants the code drew
before the file existed, a protocol names its own pool, bad files are one clear line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices.sim.participant import RANGES, ParticipantParams
from study.population import (
    FIELDS,
    Learning,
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


@given(  # within the parameters' physical ranges (a pool reaching outside them is refused)
    low=st.floats(0.01, 1),
    width=st.floats(0, 1),
    mean=st.floats(-10, 10),
    sd=st.floats(0, 5),
    scale=st.floats(0, 5),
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


@given(
    gain=st.floats(0, 2),
    exponent=st.floats(0.05, 3),
    slow=st.floats(0, 0.9),
    fast=st.floats(0, 1),
    runs=st.integers(0, 60),
    hits=st.integers(0, 6),
    late=st.integers(0, 6),
)
def test_learning_follows_the_power_law_of_practice(
    gain: float, exponent: float, slow: float, fast: float, runs: int, hits: int, late: int
) -> None:
    learning = Learning(gain, exponent, slow, fast)
    drawn = default_population().draw(np.random.default_rng(runs))
    now = learning.practised(drawn, runs, hits, late)
    later = learning.practised(drawn, runs + 1, hits, late)
    g = 1.0 + gain * (1.0 - (1.0 + runs) ** -exponent)  # Newell and Rosenbloom's power law
    for name in ("k_far", "k_near", "k_int"):
        assert math.isclose(getattr(now, name), g * getattr(drawn, name), rel_tol=1e-12)
        # practice never lowers the gains, and never takes them past 1 + skill_gain
        assert getattr(drawn, name) <= getattr(now, name) <= getattr(later, name)
        assert getattr(later, name) <= (1.0 + gain) * getattr(drawn, name) * (1 + 1e-12)
    v = (1.0 - slow) ** hits * (1.0 + fast) ** late
    assert math.isclose(now.preferred_speed, v * drawn.preferred_speed, rel_tol=1e-12)
    if late == 0 and hits > 0 and slow > 1e-6:
        assert now.preferred_speed < drawn.preferred_speed  # a collision slows it down
    untouched = {"k_far", "k_near", "k_int", "preferred_speed"}
    assert all(getattr(now, f) == getattr(drawn, f) for f in FIELDS if f not in untouched)
    # before any run it is the participant as drawn
    assert learning.practised(drawn, 0) == drawn


def test_learning_at_a_point_computed_by_hand() -> None:
    # skill_gain 0.3, exponent 0.5, after 3 runs: 1 + 0.3 (1 - 4^-0.5) = 1 + 0.3 / 2 = 1.15;
    # two timeouts (+10 % each) and one collision (-20 %): 1.1 * 1.1 * 0.8 = 0.968
    drawn = default_population().draw(np.random.default_rng(5))
    now = Learning(0.3, 0.5, 0.2, 0.1).practised(drawn, 3, collisions=1, timeouts=2)
    assert now.k_far == pytest.approx(1.15 * drawn.k_far, rel=1e-12)
    assert now.preferred_speed == pytest.approx(0.968 * drawn.preferred_speed, rel=1e-12)


def test_a_pool_without_learning_keeps_its_participants_as_drawn() -> None:
    first = load_population(FIRST)
    assert first.learning == Learning()
    p = first.draw(np.random.default_rng(3))
    assert first.learning.practised(p, 12, 2, 2) is p
    with pytest.raises(ValueError, match="count from 0"):
        first.learning.practised(p, -1)
    assert default_population().learning.skill_gain > 0  # the default pool learns


def test_the_practised_user_keeps_its_gains_but_slows_after_a_collision() -> None:
    # the performance protocol's one practised user: at the plateau of practice, so its measured
    # runs steer as drawn, but a collision makes it more careful in that condition (Fuller 2005)
    expert = load_protocol("performance").population
    p = expert.draw(np.random.default_rng(4))
    after_practice = expert.learning.practised(p, 12)
    assert after_practice == p
    careful = expert.learning.practised(p, 5, collisions=1)
    assert careful.k_near == p.k_near
    assert careful.preferred_speed == pytest.approx(0.9 * p.preferred_speed, rel=1e-12)


@pytest.mark.parametrize(
    ("learning", "message"),
    [
        ("[learning]\nwisdom = 1.0\n", r"learning\.wisdom: unknown key"),
        ("[learning]\nskill_gain = -0.1\n", r"learning\.skill_gain: must be a number from 0"),
        ("[learning]\ncollision_slowdown = 1.0\n", r"collision_slowdown: must be a number"),
        ('[learning]\nexponent = "fast"\n', r"learning\.exponent: must be a number"),
        ("learning = 3\n", r"\[learning\]: must be a table"),
    ],
)
def test_bad_learning_entries_are_named(learning: str, message: str) -> None:
    top, rest = _pool_text().split("\n[learning]")
    top += "\n"
    params = rest[rest.index("[parameters]") :]
    assert parse_population(top + params).learning == Learning()  # none: it does not learn
    bad = learning + top + params if learning.startswith("learning") else top + learning + params
    with pytest.raises(PopulationError, match=message):
        parse_population(bad)


def _outside(name: str) -> list[float]:
    """Values just outside a parameter's physical range."""
    low, high, open_low = RANGES[name]
    out = [low if open_low else low - 0.5]
    if math.isfinite(high):
        out.append(high + 0.5)
    return out


@pytest.mark.parametrize("name", FIELDS)
def test_a_parameter_outside_its_physical_range_is_refused(name: str) -> None:
    # a negative hand stiffness ran a whole session of collisions; a negative gain steered away
    for value in _outside(name):
        text = _pool_text(**{name: f'{{ distribution = "fixed", value = {value} }}'})
        with pytest.raises(PopulationError, match=rf"^parameters\.{name}: must be "):
            parse_population(text)
        with pytest.raises(PopulationError, match=f"can draw {value:g}"):
            parse_population(text)
    low, high, open_low = RANGES[name]
    edges = ([] if open_low else [low]) + ([high] if math.isfinite(high) else [low + 1.0])
    for value in edges:  # the range's own edges are in it
        pool = parse_population(
            _pool_text(**{name: f'{{ distribution = "fixed", value = {value} }}'})
        )
        assert getattr(pool.draw(np.random.default_rng(1)), name) == value


def test_a_law_that_can_reach_outside_the_range_is_refused() -> None:
    unclipped = '{ distribution = "normal", mean = 300.0, sd = 20.0 }'
    with pytest.raises(
        PopulationError, match=r"hand_stiffness: .*can draw -inf \(a normal law needs a min\)"
    ):
        parse_population(_pool_text(hand_stiffness=unclipped))
    clipped = '{ distribution = "normal", mean = 300.0, sd = 20.0, min = 100.0 }'
    assert parse_population(_pool_text(hand_stiffness=clipped)).parameters["hand_stiffness"]
    with pytest.raises(PopulationError, match="haptic_yield: must be at least 0 and at most 1"):
        parse_population(
            _pool_text(haptic_yield='{ distribution = "uniform", low = 0.5, high = 1.2 }')
        )
    with pytest.raises(PopulationError, match="haptic_yield"):  # unbounded above
        parse_population(
            _pool_text(haptic_yield='{ distribution = "lognormal", mu = -1, sigma = 0.2 }')
        )
    with pytest.raises(PopulationError, match="k_far: must be at least 0, but can draw -"):
        parse_population(_pool_text(k_far='{ distribution = "skill", scale = -0.8 }'))
    # a skill factor that can be negative makes every skill-scaled gain so
    text = _pool_text().replace('distribution = "lognormal"', 'distribution = "normal"', 1)
    text = text.replace("mu = 0.135", "mean = 1.0").replace("sigma = 0.15", "sd = 0.15")
    with pytest.raises(PopulationError, match="k_far: must be at least 0, but can draw -inf"):
        parse_population(text)


@given(
    st.sampled_from(FIELDS),
    st.floats(-5.0, 5.0, allow_nan=False),
    st.floats(0.0, 5.0, allow_nan=False),
)
def test_every_pool_that_loads_draws_within_the_ranges(name: str, low: float, width: float) -> None:
    lo, hi, open_low = RANGES[name]
    reaches_out = (low <= lo if open_low else low < lo) or low + width > hi
    text = _pool_text(
        **{name: f'{{ distribution = "uniform", low = {low!r}, high = {low + width!r} }}'}
    )
    if reaches_out:  # refused exactly when its law can draw outside the range
        with pytest.raises(PopulationError, match=rf"^parameters\.{name}: must be "):
            parse_population(text)
        return
    pool = parse_population(text)
    for seed in range(5):
        value = getattr(pool.draw(np.random.default_rng(seed)), name)
        assert value > lo if open_low else value >= lo
        assert value <= hi
