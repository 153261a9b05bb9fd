"""``study power``: whole synthetic studies simulated on a process pool and on Dask, the power
table they give, and its resumption."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from study.power import (
    EFFECTS,
    PowerError,
    Progress,
    SessionCache,
    cache_path,
    clopper_pearson,
    make_spec,
    parse_sizes,
    power_table,
    run_sessions,
    simulate_session,
)
from study.protocol import load_protocol
from study.session import run_session
from study.store import read
from study.subjects import add_subject, make_plan

ROOT = Path(__file__).resolve().parents[2]


def quick_protocol(tmp: Path, extra: str = "") -> Path:
    """The paper's protocol on a 1 m course (line 2 at 0.5 m), practice 1 s: a session in about
    a second of this machine's time."""
    course = (ROOT / "protocols/courses/s-corridor.toml").read_text()
    for old, new in (("line2 = 2.2", "line2 = 0.9"), ("point3 = 4.94", "point3 = 1.1"),
                     ("finish = 9.4", "finish = 1.4")):  # fmt: skip
        assert old in course
        course = course.replace(old, new)
    (tmp / "short-course.toml").write_text(course)
    text = (ROOT / "protocols/paper.toml").read_text()
    for old, new in (
        ('"courses/s-corridor.toml"', '"short-course.toml"'),
        ('name = "paper"', 'name = "quick"'),
        ("synthetic_s = 20.0", "synthetic_s = 1.0"),
        ("time_limit_s = 100.0", "time_limit_s = 30.0"),
    ):
        assert old in text
        text = text.replace(old, new)
    path = tmp / "quick.toml"
    path.write_text(text + extra)
    return path


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return quick_protocol(tmp_path_factory.mktemp("quick"))


@pytest.fixture(scope="module")
def reference(quick: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 2:3 x 2 power run on one worker, in this process: its sessions and its table."""
    spec = make_spec(str(quick), "2:3", 2, 3)
    cache = SessionCache(cache_path(tmp_path_factory.mktemp("ref"), spec))
    assert run_sessions(spec, cache, jobs=1) == 6
    rows, per_study = power_table(spec, cache.results)
    return {"spec": spec, "results": dict(cache.results), "rows": rows, "studies": per_study}


def test_sample_sizes_parse() -> None:
    assert parse_sizes("4:20:2") == (4, 6, 8, 10, 12, 14, 16, 18, 20)
    assert parse_sizes("4:7") == (4, 5, 6, 7)
    assert parse_sizes("10,4,6,6") == (4, 6, 10)
    assert parse_sizes("8") == (8,)
    for bad, message in (("4:2", "first <= last"), ("1:4", "2-999"), ("4:8:0", "step >= 1"),
                         ("four", "first:last:step"), ("4:6:1:2", "first:last:step"),
                         ("", "first:last:step")):  # fmt: skip
        with pytest.raises(PowerError, match=message):
            parse_sizes(bad)


@given(st.integers(1, 300), st.data())
@settings(max_examples=60, deadline=None)
def test_clopper_pearson_agrees_with_statsmodels(n: int, data: st.DataObject) -> None:
    """Checked against statsmodels' own exact ('beta') interval, computed independently."""
    from statsmodels.stats.proportion import proportion_confint

    k = data.draw(st.integers(0, n))
    low, high = clopper_pearson(k, n)
    ref_low, ref_high = proportion_confint(k, n, alpha=0.05, method="beta")
    assert low == pytest.approx(0.0 if k == 0 else ref_low, abs=1e-12)
    assert high == pytest.approx(1.0 if k == n else ref_high, abs=1e-12)
    assert low <= k / n <= high


def _fake_session(rng: np.random.Generator, haptic_effect: float) -> dict[str, Any]:
    """A session's result as simulate_session gives it, with d_rms drawn around 0.1 m and the
    haptic conditions ``haptic_effect`` lower."""
    conds = {}
    subject = rng.normal(0.0, 0.02)
    for name in ("NH/NV", "H/NV", "NH/V", "H/V"):
        y = 0.1 + subject + rng.normal(0.0, 0.01) - (haptic_effect if name.startswith("H/") else 0)
        attempt = {"outcome": "success", "time_s": 50.0, "metrics": {"d_rms": y}}
        conds[name] = {"measured": attempt, "failures": 0, "ultimate": False,
                       "attempts": [attempt]}  # fmt: skip
    return {"order": list(conds), "conditions": conds}


def test_power_counts_the_studies_that_detect_the_effect() -> None:
    """A large haptic effect is detected in every study, none of the absent ones much more
    often than alpha; an ultimate failure (no measured attempt) drops its subject."""
    spec = make_spec("paper", "6:8:2", 200, 1)
    rng = np.random.default_rng(5)
    results = {
        (spec.study_seed(r), i): _fake_session(rng, 0.05) for r in range(200) for i in range(8)
    }
    rows, per_study = power_table(spec, results)
    power = {(r.n, r.effect): r.power for r in rows}
    assert power[6, "haptic"] == power[8, "haptic"] == 1.0
    for n in (6, 8):
        for e in ("visual", "haptic x visual"):
            assert power[n, e] < 0.12  # alpha 0.05: 10 of 200 expected, 24 is p < 0.001
    assert {r["complete"] for r in per_study} == {6, 8}
    gone = results[(spec.study_seed(0), 1)]["conditions"]["H/V"]
    gone["measured"] = None
    gone["ultimate"] = True
    _, per_study = power_table(spec, results)
    assert per_study[0]["complete"] == 5  # n = 6, study 0: subject 2 left out
    # the p-values are those of the report's own ANOVA on the same table
    from study.analysis import stats

    long = pd.DataFrame(
        [{"subject": f"S{i + 1:02d}", "condition": c,
          "y": results[(spec.study_seed(3), i)]["conditions"][c]["measured"]["metrics"]["d_rms"]}
         for i in range(8) for c in ("NH/NV", "H/NV", "NH/V", "H/V")]
    )  # fmt: skip
    ref = {r["effect"]: r["p"] for r in stats.rm_anova_2x2(stats.complete_wide(long, "y",
           ["NH/NV", "H/NV", "NH/V", "H/V"]))}  # fmt: skip
    row = next(r for r in per_study if r["n"] == 8 and r["study"] == 3)
    assert {e: row[e] for e in EFFECTS["anova_2x2"]} == ref


def test_a_session_without_logs_keeps_the_same_records(quick: Path, tmp_path: Path) -> None:
    """The same synthetic subject, its session run with logs and without: the same records (the
    trial loop is the same; only the log fields differ)."""
    proto = load_protocol(str(quick))
    recs = []
    for keep in (True, False):
        data = tmp_path / f"logs-{keep}"
        add_subject(data, "S01", consent_given=True, form_version="synthetic", synthetic=True)
        make_plan(data, "S01", proto, seed=17)
        run_session(data, "S01", proto, keep_logs=keep)
        files = sorted(data.glob("S01/*/*.json")) + sorted(data.glob("S01/*.json"))
        recs.append({str(f.relative_to(data)): read(f) for f in files})
        assert bool(list(data.glob("S01/*/*.mcap"))) == keep
    with_logs, without = recs
    assert with_logs.keys() == without.keys()
    for name, rec in with_logs.items():
        if isinstance(rec, dict):
            rec = {k: v for k, v in rec.items() if k not in ("log", "log_sha256", "recorded_at")}
            other = {k: v for k, v in without[name].items() if k not in ("log", "log_sha256",
                     "recorded_at")}  # fmt: skip
            assert rec == other, name
    assert any(r.get("log") is None for r in without.values() if isinstance(r, dict))


def test_a_simulated_study_is_the_demo_with_its_seed(
    quick: Path, reference: dict[str, Any], tmp_path: Path
) -> None:
    """Study 1 of the reference run is ``study demo --seed S --subjects 3``: the report of that
    demo, from its logs, gives the same primary p-values as the power run (to the precision
    of the logs' float32 signals)."""
    spec = reference["spec"]
    seed = spec.study_seed(1)
    data, reports = tmp_path / "data", tmp_path / "reports"
    cmd = [sys.executable, "-m", "study", "demo", "--protocol", str(quick), "--seed", str(seed),
           "--subjects", "3", "--data", str(data), "--reports", str(reports)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    stats_csv = next(reports.glob("*/stats/anova_2x2.csv"))
    anova = pd.read_csv(stats_csv)
    ours = next(r for r in reference["studies"] if r["n"] == 3 and r["study"] == 1)
    for effect in EFFECTS["anova_2x2"]:
        theirs = anova[(anova["measure"] == "||d|| RMS") & (anova["effect"] == effect)]
        assert len(theirs) == 1, anova
        assert float(theirs["p"].iloc[0]) == pytest.approx(ours[effect], rel=1e-3)


def _table(spec: Any, results: dict[Any, Any]) -> list[Any]:
    rows, per_study = power_table(spec, results)
    return [rows, per_study]


@pytest.mark.parametrize("jobs", [2, 16])
def test_the_process_pool_gives_the_same_table(
    reference: dict[str, Any], tmp_path: Path, jobs: int
) -> None:
    # 1 worker (the reference), 2 or 16: the same sessions and the same table
    spec = reference["spec"]
    cache = SessionCache(cache_path(tmp_path, spec))
    assert run_sessions(spec, cache, jobs=jobs) == 6
    assert cache.results == reference["results"]
    assert _table(spec, cache.results) == [reference["rows"], reference["studies"]]


def _worker_pids(address: str) -> dict[str, int]:
    from distributed import Client

    with Client(address, timeout="10s") as c:  # type: ignore[no-untyped-call]
        return dict(c.run(os.getpid))


def test_a_dask_cluster_with_a_worker_killed_mid_run(
    reference: dict[str, Any], tmp_path: Path
) -> None:
    """A LocalCluster of two workers on loopback, reached as ``tcp://``; one worker is killed
    once the first session is back: its tasks run again, and each session counts once."""
    from distributed import LocalCluster

    spec = reference["spec"]
    path = cache_path(tmp_path, spec)
    local: Any = LocalCluster
    with local(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
               host="127.0.0.1") as cluster:  # fmt: skip
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        pids = _worker_pids(address)
        assert len(pids) == 2
        killed: list[int] = []

        def kill_one() -> None:
            end = time.monotonic() + 120
            while time.monotonic() < end:
                if path.exists() and path.read_text().count("\n") >= 1:
                    victim = sorted(pids.values())[0]
                    os.kill(victim, signal.SIGKILL)
                    killed.append(victim)
                    return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_one)
        killer.start()
        cache = SessionCache(path)
        ran = run_sessions(spec, cache, jobs=2, scheduler=address)
        killer.join()
    assert killed, "no worker was killed"
    assert ran == 6
    lines = [json.loads(s) for s in path.read_text().splitlines()]
    assert len(lines) == 6  # nothing counted twice
    assert len({(r["study_seed"], r["subject"]) for r in lines}) == 6
    assert cache.results == reference["results"]
    assert _table(spec, SessionCache(path).results) == [reference["rows"], reference["studies"]]


def test_the_cache_skips_a_cut_line_and_a_duplicate(tmp_path: Path) -> None:
    path = tmp_path / "c.jsonl"
    cache = SessionCache(path)
    assert cache.add((5, 0), {"a": 1})
    assert not cache.add((5, 0), {"a": 2})
    with path.open("a") as f:
        f.write('{"study_seed": 5, "subject": 1, "res')  # a kill mid-line
    again = SessionCache(path)
    assert again.results == {(5, 0): {"a": 1}}
    assert again.add((5, 1), {"b": 1})
    assert SessionCache(path).results == {(5, 0): {"a": 1}, (5, 1): {"b": 1}}


def _power_cmd(quick: Path, tmp: Path, *extra: str, studies: int = 2) -> list[str]:
    return [sys.executable, "-m", "study", "power", "--protocol", str(quick), "--subjects", "2:3",
            "--studies", str(studies), "--seed", "3", "--data", str(tmp / "data"), "--reports",
            str(tmp / "reports"), *extra]  # fmt: skip


@pytest.mark.parametrize(("jobs", "studies"), [(1, 2), (2, 6)])
def test_study_power_interrupted_resumes_to_the_same_table(
    quick: Path, reference: dict[str, Any], tmp_path: Path, jobs: int, studies: int
) -> None:
    """SIGTERM once two sessions are kept: exit 130 at once (not after the sessions queued on
    the pool), one line, no worker left running and no session's temporary folder left
    behind; the same command then runs only the rest, and its sessions are those of the
    uninterrupted run (and so is its table, for the same run)."""
    cmd = _power_cmd(quick, tmp_path, "--jobs", str(jobs), studies=studies)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    store = tmp_path / "data" / "power"
    end = time.monotonic() + 120
    while time.monotonic() < end:
        files = list(store.glob("*.jsonl"))
        if files and files[0].read_text().count("\n") >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 8.0
    assert proc.returncode == 130, err
    errors = [line for line in err.splitlines() if not line.startswith("power: [")]
    assert len(errors) == 1, err  # one line besides the progress lines
    assert "resume" in errors[0]
    left = subprocess.run(["pgrep", "-f", str(tmp_path / "data")], capture_output=True)
    assert left.returncode == 1, left.stdout  # no worker still running
    assert not list(scratch.glob("study-power-*"))
    total = 3 * studies
    kept = next(store.glob("*.jsonl")).read_text().count("\n")
    assert 2 <= kept < total
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"({total - kept} simulated now, {kept} kept from before)" in again.stdout
    results = SessionCache(next(store.glob("*.jsonl"))).results
    assert len(results) == total
    assert {k: results[k] for k in reference["results"]} == reference["results"]
    if studies != 2:
        return
    table = pd.read_csv(tmp_path / "reports/power/quick/power.csv")
    ref = pd.DataFrame([r.__dict__ for r in reference["rows"]])
    pd.testing.assert_frame_equal(table, ref)
    for r in table.itertuples():  # the terminal's summary gives each power with its interval
        assert f"{r.n}: {r.power:.2f} [{r.low:.2f}, {r.high:.2f}]" in again.stdout
    md = (tmp_path / "reports/power/quick/power.md").read_text()
    assert "| 3 |" in md
    assert "Clopper-Pearson" in md
    assert (tmp_path / "reports/power/quick/power.png").stat().st_size > 10_000
    per_study = pd.read_csv(tmp_path / "reports/power/quick/studies.csv")
    assert len(per_study) == 4
    assert math.isfinite(float(per_study["haptic"].iloc[0]))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--subjects", "9:3"], "subjects: '9:3': needs first <= last"),
        (["--studies", "0"], "studies: must be 1-100000"),
        (["--scheduler", "yarn"], "scheduler: 'yarn': processes, local"),
        (["--population", "/no/such.toml"], "/no/such.toml: cannot read"),
        (["--jobs", "0"], "jobs: must be >= 1"),
        (["--protocol", "nope"], "nope"),
        (["--rig", "sim-person"], "power simulates synthetic participants on the simulated lab"),
        (["--rig", "/no/such-rig.toml"], "/no/such-rig.toml: no such file"),
    ],
)
def test_bad_power_input_is_one_line(args: list[str], message: str, tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "study", "power", "--data", str(tmp_path / "d"), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert message in r.stderr
    assert r.stderr.strip().count("\n") == 0, r.stderr


def test_a_protocol_without_a_primary_analysis_is_refused(tmp_path: Path) -> None:
    text = quick_protocol(tmp_path).read_text()
    head, _, tail = text.partition("[analysis]")
    tail = tail.split("[[conditions]]", 1)[1]
    path = tmp_path / "none.toml"
    path.write_text(head + "[[conditions]]" + tail)
    with pytest.raises(PowerError, match="declares no primary analysis"):
        make_spec(str(path), "4", 1, 1)


def test_a_worker_with_another_protocol_file_refuses_the_job(quick: Path, tmp_path: Path) -> None:
    spec = make_spec(str(quick), "2", 1, 1)
    job = spec.jobs()[0]
    import dataclasses

    with pytest.raises(PowerError, match="differs from the one the run planned"):
        simulate_session(dataclasses.replace(job, protocol_sha256="0" * 64))
    with pytest.raises(PowerError, match="files differ from the planning machine's"):
        simulate_session(dataclasses.replace(job, code="0" * 16))


def test_the_store_is_another_runs_after_a_code_change(quick: Path, tmp_path: Path) -> None:
    """A copy of the project with one participant default changed has another code digest, so
    its power runs do not reuse this code's sessions."""
    import shutil

    from study.power import code_digest

    copy = tmp_path / "copy"
    for pkg in ("controller", "devices", "study", "protocols"):
        shutil.copytree(ROOT / pkg, copy / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    probe = "from study.power import code_digest; print(code_digest())"
    same = subprocess.run([sys.executable, "-c", probe], cwd=copy, capture_output=True,
                          text=True, check=True)  # fmt: skip
    assert same.stdout.strip() == code_digest()
    part = copy / "devices/sim/participant.py"
    part.write_text(part.read_text() + "\n# recalibrated\n")
    changed = subprocess.run([sys.executable, "-c", probe], cwd=copy, capture_output=True,
                             text=True, check=True)  # fmt: skip
    assert changed.stdout.strip() != code_digest()


def test_dask_localcluster_gives_the_same_table(reference: dict[str, Any], tmp_path: Path) -> None:
    spec = reference["spec"]
    cache = SessionCache(cache_path(tmp_path, spec))
    assert run_sessions(spec, cache, jobs=2, scheduler="local") == 6
    assert cache.results == reference["results"]


def test_the_progress_says_the_time_left() -> None:
    import io

    now = [100.0]
    out = io.StringIO()
    bar = Progress(total=50, already=10, stream=out, clock=lambda: now[0])
    assert bar.eta() is None
    assert "10/50 sessions" in bar.text()
    now[0] += 30.0
    for _ in range(3):
        bar.step()  # 3 sessions in 30 s: 10 s each, 37 left
    assert bar.eta() == pytest.approx(370.0)
    assert bar.text().endswith("13/50 sessions, 6 min 10 s left")
    # not a terminal: a line at each tenth of the run, none yet (10/50 and 13/50: both 2 tenths)
    assert out.getvalue() == ""
    bar.step()
    bar.step()  # 15/50: 3 tenths; 5 sessions in 30 s, 35 left: 210 s
    lines = out.getvalue().splitlines()
    assert lines == ["power: [########....................] 15/50 sessions, 3 min 30 s left"]


def test_a_pilot_pool_replaces_the_protocols(quick: Path, tmp_path: Path) -> None:
    """--population: the sessions draw from that pool, and its results are kept apart."""
    pool = tmp_path / "pilot.toml"
    text = (ROOT / "protocols/populations/default.toml").read_text()
    pool.write_text(text.replace('name = "default"', 'name = "pilot"'))
    plain = make_spec(str(quick), "2", 1, 1)
    pilot = make_spec(str(quick), "2", 1, 1, population=str(pool))
    assert pilot.protocol.population.name == "pilot"
    assert pilot.protocol.population.sha256 != plain.protocol.population.sha256
    assert cache_path(tmp_path, pilot) != cache_path(tmp_path, plain)
    job = pilot.jobs()[0]
    assert job.population == str(pool.resolve())
    assert job.population_sha256 == pilot.protocol.population.sha256


def test_a_rig_that_changes_the_lab_runs_every_session_on_its_lab(
    quick: Path, tmp_path: Path
) -> None:
    """--rig: a simulated rig's [lab.robot] changes reach every session (the job names the lab
    whole, so a worker runs it whatever rig files it has), and its results are kept apart."""
    import dataclasses

    rig = tmp_path / "servo.toml"
    rig.write_text(
        'kind = "simulated"\nprofile = "lab"\nparticipant = "synthetic"\n'
        "[lab.robot]\ntraction_std = 0\nspeed_error_std = 0.3\n"
    )
    plain = make_spec(str(quick), "2", 1, 1)
    servo = make_spec(str(quick), "2", 1, 1, rig=str(rig))
    assert plain.profile == "lab"
    assert servo.profile == "lab+robot.speed_error_std=0.3+robot.traction_std=0.0"
    assert cache_path(tmp_path, servo) != cache_path(tmp_path, plain)
    job = servo.jobs()[0]
    assert job.profile == servo.profile
    assert simulate_session(job) != simulate_session(plain.jobs()[0])
    with pytest.raises(PowerError, match="has no simulated lab 'moon'"):
        simulate_session(dataclasses.replace(job, profile="moon"))


def test_a_latin_square_studys_subjects_take_its_rows_in_turn(quick: Path, tmp_path: Path) -> None:
    """Planned one per folder, as a power run's sessions are, subject i still gets row i."""
    from study.orders import latin_square_order

    text = quick.read_text().replace('policy = "random"', 'policy = "latin-square"', 1)
    path = quick.parent / "quick-latin.toml"
    path.write_text(text)
    proto = load_protocol(str(path))
    names = [c.name for c in proto.conditions]
    for i in range(5):
        data = tmp_path / f"s{i}"
        add_subject(data, "S01", consent_given=True, form_version="synthetic", synthetic=True)
        plan = make_plan(data, "S01", proto, seed=i, index=i)
        assert list(plan.order) == [names[k] for k in latin_square_order(4, i)]


def test_a_persons_session_keeps_its_logs(tmp_path: Path) -> None:
    from study.rig import RigError, load_rig

    with pytest.raises(RigError, match="keeps its logs"):
        run_session(tmp_path, "A", load_protocol("paper"), rig=load_rig("sim-person"),
                    keep_logs=False)  # fmt: skip
    assert not any(tmp_path.iterdir())
