"""``study power``: how many participants a study needs, by simulating whole synthetic studies.

For each sample size ``n`` and each of ``studies`` replicates ``r``, the study is exactly the one
``study demo --seed S --subjects n`` runs, with ``S = seed x 100000 + r``: subjects ``S01..Snn``
planned with the seeds ``S x 1000 + i`` (row ``i`` of a Latin square when the protocol asks for
one), each session run by :func:`study.session.run_session` on the simulated lab with its
practice, redo of failures and ultimate failures, through the same trial loop as every command.
Only the trials' logs are not written (``keep_logs=False``). The sizes are nested: the study of
size 4 of replicate ``r`` is the first 4 subjects of its study of size 12, as the demo's are (the
subjects of a smaller demo are the first of a larger one with the same seed), so one session
serves every size that includes its subject.

Each study's outcome of the protocol's primary analysis (``[analysis]``) comes from the
sessions' own records: the measured attempt's metric over the degraded segment (the values the
report recomputes from the logs), through the same statistics functions as ``study report``
(:mod:`study.analysis.stats`). The power of an effect at size ``n`` is the share of the
``studies`` replicates whose test gives p < alpha, with a Clopper-Pearson 95 % interval; a test
that cannot be computed (fewer than two complete subjects, a mixed model that did not converge)
counts as no detection.

Every session's result is appended, as it arrives, to a JSON-lines file keyed by the
protocol's, course's and pool's SHA-256, the rig profile and the project's code
(:func:`code_digest`), each line by its
study seed and subject: an interrupted run continues where it stopped, and a larger
``--studies`` or ``--subjects`` reuses what is there. The sessions run on a local process pool,
on Dask's LocalCluster, or on an existing Dask scheduler; their results depend only on their
seeds, so the power table is the same on 1 worker or 16. See docs/power.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MAX_STUDIES = 100_000  #: replicates per power run (the study seeds are seed x this + r)
MAX_SUBJECTS = 999  #: a study's largest size (the subjects' seeds are study seed x 1000 + i)
#: The effects each declared test reports, in the order of the table.
EFFECTS = {
    "anova_2x2": ("haptic", "visual", "haptic x visual"),
    "anova_oneway": ("conditions",),
    "mixed_model": ("haptic", "visual", "haptic x visual"),
}
TARGET = 0.8  #: the power the table's last line looks for
SCHEMA = 1  #: of a session's result in the cache file


class PowerError(ValueError):
    """A power run that cannot be done (the message says why, in one line)."""


def parse_sizes(text: str) -> tuple[int, ...]:
    """``"4:20:2"`` (first:last:step, last included), ``"4:12"`` (step 1), ``"6"`` or
    ``"4,6,10"``: the sample sizes, ascending, each 2..999."""
    t = text.strip()
    sep = ":" if ":" in t else ","
    try:
        parts = [int(p) for p in t.split(sep)]
    except ValueError:
        parts = []
    if not parts or (sep == ":" and len(parts) not in (2, 3)):
        raise PowerError(
            f"subjects: {text!r}: give first:last:step (4:20:2), first:last or a list (4,6,8)"
        )
    if sep == ":":
        first, last = parts[0], parts[1]
        step = parts[2] if len(parts) == 3 else 1
        if step < 1 or last < first:
            raise PowerError(f"subjects: {text!r}: needs first <= last and a step >= 1")
        sizes = list(range(first, last + 1, step))
    else:
        sizes = parts
    if not sizes or any(not 2 <= n <= MAX_SUBJECTS for n in sizes):
        raise PowerError(f"subjects: {text!r}: each size must be 2-{MAX_SUBJECTS}")
    return tuple(sorted(set(sizes)))


@dataclass(frozen=True)
class SessionJob:
    """One synthetic session of a power run: subject ``subject`` (0-based) of the study with seed
    ``study_seed``. Carries what the worker checks it runs the same protocol and pool."""

    protocol: str  #: the protocol file's path (or a shipped protocol's name)
    protocol_sha256: str
    population: str | None  #: a pool file replacing the protocol's, or None
    population_sha256: str
    profile: str
    study_seed: int
    subject: int
    code: str = ""  #: the planning machine's :func:`code_digest`

    @property
    def key(self) -> tuple[int, int]:
        return self.study_seed, self.subject


@dataclass(frozen=True)
class PowerSpec:
    """What a power run simulates and analyses."""

    protocol: Any  #: study.protocol.Protocol (its population replaced by --population)
    protocol_ref: str
    population_ref: str | None
    sizes: tuple[int, ...]
    studies: int
    seed: int
    profile: str = "lab"

    def study_seed(self, replicate: int) -> int:
        return self.seed * MAX_STUDIES + replicate

    @property
    def analysis(self) -> Any:
        return self.protocol.analysis

    @property
    def effects(self) -> tuple[str, ...]:
        return EFFECTS[self.analysis.test]

    def digest(self) -> str:
        """What a cached session result depends on besides its seeds: the protocol, its course
        and pool files, the lab profile and the code that simulates (:func:`code_digest`)."""
        h = hashlib.sha256()
        for part in (
            self.protocol.sha256,
            self.protocol.course.sha256,
            self.protocol.population.sha256,
            self.profile,
            code_digest(),
            str(SCHEMA),
        ):
            h.update(part.encode() + b"\0")
        return h.hexdigest()[:16]

    def jobs(self) -> list[SessionJob]:
        """Every session the run needs: the largest size's subjects of every replicate."""
        n = max(self.sizes)
        return [
            SessionJob(
                self.protocol_ref,
                self.protocol.sha256,
                self.population_ref,
                self.protocol.population.sha256,
                self.profile,
                self.study_seed(r),
                i,
                code_digest(),
            )
            for r in range(self.studies)
            for i in range(n)
        ]


def make_spec(
    protocol: str,
    sizes: str,
    studies: int,
    seed: int,
    population: str | None = None,
    rig: str = "sim-lab",
) -> PowerSpec:
    """The run's spec, every input checked (PowerError, ProtocolError, PopulationError or
    RigError). ``rig``: a simulated rig with synthetic participants, whose lab (its profile and
    any ``[lab.*]`` changes) every session runs on."""
    from study.population import load_population
    from study.protocol import load_protocol
    from study.rig import load_rig

    the_rig = load_rig(rig)
    if not the_rig.synthetic_lab:
        raise PowerError(
            f"rig {the_rig.name}: power simulates synthetic participants on the simulated lab "
            '(kind = "simulated", participant = "synthetic")'
        )

    if not 1 <= studies <= MAX_STUDIES:
        raise PowerError(f"studies: must be 1-{MAX_STUDIES}, got {studies}")
    if seed < 0:
        raise PowerError(f"seed: must be >= 0, got {seed}")
    proto = load_protocol(protocol)
    if proto.analysis is None:
        raise PowerError(
            f"protocol {proto.name}: declares no primary analysis ([analysis]); power is the "
            "chance that analysis detects the effect"
        )
    if proto.analysis.test != "anova_oneway" and len(proto.conditions) != 4:
        raise PowerError(
            f"protocol {proto.name}: analysis.test = {proto.analysis.test} needs the four "
            "conditions of the 2 x 2 design"
        )
    pop_ref = None
    if population is not None:
        pop_ref = str(Path(population).resolve())
        proto = dataclasses.replace(proto, population=load_population(pop_ref))
    ref = str(proto.path) if proto.path is not None else proto.name
    return PowerSpec(proto, ref, pop_ref, parse_sizes(sizes), studies, seed, the_rig.profile)


# --- one session ---------------------------------------------------------------------------------

_CODE: list[str] = []


def code_digest() -> str:
    """SHA-256 (16 hex digits) of the project's own files that a session's result comes from:
    every ``.py`` and ``.toml`` of the ``controller``, ``devices``, ``study`` and ``protocols``
    packages. A change to any of them (a recalibrated participant, a fixed controller) makes
    the stored sessions another run's; a cluster worker with other code refuses the job."""
    if not _CODE:
        import controller
        import devices
        import protocols
        import study

        h = hashlib.sha256()
        for pkg in (controller, devices, study, protocols):
            root = Path(next(iter(pkg.__path__)))
            for f in sorted(root.rglob("*")):
                if f.suffix in (".py", ".toml") and "__pycache__" not in f.parts:
                    h.update(f"{pkg.__name__}/{f.relative_to(root)}".encode() + b"\0")
                    h.update(f.read_bytes() + b"\0")
        _CODE.append(h.hexdigest()[:16])
    return _CODE[0]


_PROTOCOLS: dict[tuple[str, str | None], Any] = {}


def _protocol_of(job: SessionJob) -> Any:
    """The job's protocol (loaded once per worker), checked to be the one the run planned."""
    from study.population import load_population
    from study.protocol import load_protocol

    key = (job.protocol, job.population)
    if key not in _PROTOCOLS:
        proto = load_protocol(job.protocol)
        if job.population is not None:
            proto = dataclasses.replace(proto, population=load_population(job.population))
        _PROTOCOLS[key] = proto
    proto = _PROTOCOLS[key]
    if proto.sha256 != job.protocol_sha256 or proto.population.sha256 != job.population_sha256:
        raise PowerError(
            f"{job.protocol}: this worker's protocol or pool file differs from the one the run "
            "planned with (another SHA-256); give every worker the same files"
        )
    return proto


def simulate_session(job: SessionJob) -> dict[str, Any]:
    """Run the job's synthetic session (in a temporary folder, without logs) and return what the
    power analysis needs of it: per condition, the measured attempt's metrics, the failures, and
    every attempt that ran to an outcome."""
    from devices.sim.profiles import profile_named
    from study.rig import Rig
    from study.session import run_session
    from study.subjects import add_subject, make_plan

    if job.code and job.code != code_digest():
        raise PowerError(
            f"this worker's teleop-study files differ from the planning machine's (code "
            f"{code_digest()}, not {job.code}): install the same version on every worker"
        )
    protocol = _protocol_of(job)
    # the job names its lab whole (a profile and any changes a rig made to it), so every worker
    # runs the planning machine's lab with synthetic participants, whatever rig files it has
    if profile_named(job.profile) is None:
        raise PowerError(f"this worker has no simulated lab {job.profile!r}")
    rig = Rig("power", "simulated", job.profile, "synthetic", Path(job.profile))
    sid = f"S{job.subject + 1:02d}"
    with tempfile.TemporaryDirectory(prefix="study-power-", dir=_SCRATCH) as tmp:
        data = Path(tmp)
        add_subject(data, sid, consent_given=True, form_version="synthetic", synthetic=True)
        plan = make_plan(
            data, sid, protocol, seed=job.study_seed * 1000 + job.subject, index=job.subject
        )
        run_session(data, sid, protocol, rig=rig, keep_logs=False)
        return session_summary(data / sid, protocol, plan.order)


def session_summary(sdir: Path, protocol: Any, order: Sequence[str]) -> dict[str, Any]:
    """A finished session's records as the power analysis reads them."""
    from study.session import _failures, _slug, _ultimate
    from study.store import read

    out: dict[str, Any] = {"order": list(order), "conditions": {}}
    for cond in protocol.conditions:
        cdir = sdir / _slug(cond.name)
        recs = [read(f) for f in sorted(cdir.glob("attempt-*.json"))]
        attempts, measured = [], None
        for r in recs:
            if r["outcome"] == "aborted":
                continue  # the rig's or the experimenter's, never analysed
            a = {"outcome": r["outcome"], "time_s": r["time_s"], "metrics": r["metrics_degraded"]}
            attempts.append(a)
            if measured is None and r["counts"] == "measured" and r["outcome"] == "success":
                measured = a  # the report's measured attempt: a success that counts
        out["conditions"][cond.name] = {
            "measured": measured,
            "failures": sum(1 for r in recs if r["outcome"] in _failures(protocol)),
            "ultimate": _ultimate(recs, protocol),
            "attempts": attempts,
        }
    return out


# --- one study's analysis ------------------------------------------------------------------------


def _value(attempt: Mapping[str, Any], measure: str) -> float:
    v = attempt["time_s"] if measure == "time_s" else attempt["metrics"][measure]
    return math.nan if v is None else float(v)


def study_p_values(
    sessions: Sequence[Mapping[str, Any]], protocol: Any
) -> tuple[dict[str, float], int]:
    """The primary test's p-value of each effect for one study (its sessions, subject order),
    and the number of complete subjects it used. nan: the test could not be computed."""
    import numpy as np
    import pandas as pd

    from study.analysis import stats

    analysis = protocol.analysis
    measure = analysis.primary
    conds = [c.name for c in protocol.conditions]
    haptic = {c.name: c.haptic for c in protocol.conditions}
    visual = {c.name: c.visual for c in protocol.conditions}
    rows, attempts = [], []
    for k, s in enumerate(sessions):
        sid = f"S{k + 1:02d}"
        for name, c in s["conditions"].items():
            if c["measured"] is not None:
                rows.append(
                    {"subject": sid, "condition": name, "y": _value(c["measured"], measure)}
                )
            for a in c["attempts"]:
                if measure == "time_s" and a["outcome"] != "success":
                    continue
                attempts.append(
                    {"subject": sid, "haptic": haptic[name], "visual": visual[name],
                     "y": _value(a, measure)}
                )  # fmt: skip
    effects = EFFECTS[analysis.test]
    p = dict.fromkeys(effects, math.nan)
    long = pd.DataFrame(rows, columns=["subject", "condition", "y"])
    wide = stats.complete_wide(long, "y", conds)
    n = len(wide)
    with np.errstate(all="ignore"):
        if analysis.test == "anova_2x2":
            for r in stats.rm_anova_2x2(wide):
                p[r["effect"]] = r["p"]
        elif analysis.test == "anova_oneway":
            one = stats.rm_anova_oneway(wide)
            if one is not None:
                p["conditions"] = one["p_gg"]
        else:
            frame = pd.DataFrame(attempts, columns=["subject", "haptic", "visual", "y"])
            mm = stats.mixed_model(frame, "y")
            n = int(frame["subject"].nunique())
            if mm is not None and mm.get("converged"):
                for c in mm.get("coefficients", []):
                    if c["term"] in p:
                        p[c["term"]] = c["p"]
    return p, n


# --- the cache -----------------------------------------------------------------------------------


class SessionCache:
    """The run's session results, one JSON line each, appended (and flushed) as they come; a
    line cut off by a kill is ignored, and a session found twice counts once."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.results: dict[tuple[int, int], dict[str, Any]] = {}
        if path.exists():
            with path.open("rb") as f:
                for raw in f:
                    try:
                        line = json.loads(raw)
                        key = (int(line["study_seed"]), int(line["subject"]))
                        self.results.setdefault(key, line["result"])
                    except (ValueError, KeyError, TypeError):
                        continue  # the last line of a killed run, cut off
            self._ensure_newline()

    def _ensure_newline(self) -> None:
        with self.path.open("rb+") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() and (f.seek(-1, os.SEEK_END), f.read(1))[1] != b"\n":
                f.write(b"\n")

    def add(self, key: tuple[int, int], result: dict[str, Any]) -> bool:
        """Keep one session's result; False if it was already here (a task run twice)."""
        if key in self.results:
            return False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"study_seed": key[0], "subject": key[1], "result": result})
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.results[key] = result
        return True


# --- running the sessions ------------------------------------------------------------------------


#: The local pool's folder for its workers' sessions (set in the main process before it forks
#: them): removed by the main process once the workers have stopped, so a worker killed while
#: it made or removed its own folder leaves nothing behind. None: the system's temporary folder.
_SCRATCH: str | None = None


def _worker_init() -> None:
    """A pool worker leaves Ctrl-C to the main process (which stops the pool), and ends on
    SIGTERM by unwinding (its session's temporary folder is removed)."""
    import signal

    from study.interrupts import keep_lost_interrupts

    def _end(signum: int, frame: object) -> None:
        raise SystemExit(1)

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _end)
    keep_lost_interrupts(signal.SIGTERM, (SystemExit,))  # one raised in numba's compiler


def _pool_session(job: SessionJob) -> dict[str, Any]:
    """:func:`simulate_session` in a pool worker: SIGTERM unwinds the session (its temporary
    folder removed), then ends the worker, rather than letting it take the next job."""
    try:
        return simulate_session(job)
    except SystemExit:
        os._exit(1)


def _stop_pool(pool: Any) -> None:
    """Cancel what has not started and end the workers (SIGTERM, then SIGKILL after 5 s)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # (shutdown forgets it)
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(OSError, ValueError):
            proc.terminate()
    deadline = time.monotonic() + 5.0
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)
    # The pool's manager thread closes its wake-up pipe as it ends; Python 3.11's exit hook
    # writes to that pipe unless it is closed already, so a thread still ending at exit raced it
    # ("OSError: Bad file descriptor" printed after the one-line error). Let it end first.
    if manager is not None:
        manager.join(5.0)


def _pool_run(
    todo: list[SessionJob], jobs: int, done: Callable[[SessionJob, dict[str, Any]], None]
) -> None:
    """The sessions on a local process pool (forked); a worker that dies takes its pool with it,
    so the rest run on a new pool (a session never counts twice: ``done`` keys it). Ctrl-C or
    SIGTERM (KeyboardInterrupt here) stops the workers at once; what came back is kept."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing import get_context

    global _SCRATCH
    left = list(todo)
    broken = 0
    _SCRATCH = tempfile.mkdtemp(prefix="study-power-")
    try:
        while left:
            finished: set[tuple[int, int]] = set()
            pool = ProcessPoolExecutor(
                max_workers=jobs, mp_context=get_context("fork"), initializer=_worker_init
            )
            try:
                futures = {pool.submit(_pool_session, job): job for job in left}
                pending = set(futures)
                while pending:
                    ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in ready:
                        job = futures[fut]
                        done(job, fut.result())
                        finished.add(job.key)
                pool.shutdown()
            except BrokenProcessPool:
                _stop_pool(pool)
                broken += 1
                if broken > 3:
                    raise PowerError(
                        "the process pool's workers kept dying (out of memory?)"
                    ) from None
            except BaseException:
                _stop_pool(pool)
                raise
            left = [j for j in left if j.key not in finished]
    finally:
        shutil.rmtree(_SCRATCH, ignore_errors=True)  # the workers have stopped
        _SCRATCH = None


def _dask_run(
    todo: list[SessionJob],
    jobs: int,
    scheduler: str,
    done: Callable[[SessionJob, dict[str, Any]], None],
    digest: str,
) -> None:
    """The sessions on Dask: a LocalCluster of ``jobs`` single-threaded worker processes
    (``scheduler = "local"``) or the scheduler at ``tcp://HOST:PORT``. A lost worker's tasks are
    re-run by the scheduler on another (each task's key names its session)."""
    import logging

    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise PowerError(
            "Dask is not installed: pip install 'teleop-study[cluster]' (or use --scheduler "
            "processes)"
        ) from None
    with contextlib.ExitStack() as stack:
        if scheduler == "local":
            cluster = stack.enter_context(
                LocalCluster(  # type: ignore[no-untyped-call]
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))  # type: ignore[no-untyped-call]
        else:
            try:
                connect: Any = Client
                client = stack.enter_context(connect(scheduler, timeout="15s"))
            except (OSError, TimeoutError) as exc:
                raise PowerError(f"scheduler {scheduler}: cannot connect ({exc})") from None
        futures = {
            client.submit(
                simulate_session,
                job,
                key=f"study-power-{digest}-{job.study_seed}-{job.subject}",
                pure=False,
            ): job
            for job in todo
        }
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            done(futures[fut], fut.result())


@dataclass
class Progress:
    """Sessions done and the estimated time left, on stderr: a bar redrawn on a terminal, a
    line at every tenth of the run otherwise (a batch job's log)."""

    total: int
    already: int
    stream: Any = None
    clock: Callable[[], float] = time.monotonic
    count: int = 0

    def __post_init__(self) -> None:
        self.stream = self.stream or sys.stderr
        self.on_terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self.started = self.clock()
        self._tenth = 10 * self.already // max(1, self.total)
        self.draw()

    def step(self) -> None:
        self.count += 1
        self.draw()

    def eta(self) -> float | None:
        """s left at the rate of this run's sessions so far (None before the first)."""
        if self.count == 0:
            return None
        left = self.total - self.already - self.count
        return (self.clock() - self.started) / self.count * left

    def text(self) -> str:
        width = 28
        done = self.already + self.count
        filled = width * done // max(1, self.total)
        eta = self.eta()
        tail = "" if eta is None else f", {_duration(eta)} left"
        return f"power [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} sessions{tail}"

    def draw(self) -> None:
        if self.on_terminal:
            from study.console import status_line

            self.stream.write(status_line(self.text()))
            self.stream.flush()
            return
        tenth = 10 * (self.already + self.count) // max(1, self.total)
        if self.count and tenth > self._tenth:
            self._tenth = tenth
            self.stream.write(self.text().replace("power [", "power: [", 1) + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.on_terminal:
            self.stream.write("\n")


def _duration(s: float) -> str:
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{s // 60:.0f} min {s % 60:02.0f} s"
    return f"{s // 3600:.0f} h {s % 3600 / 60:02.0f} min"


def check_scheduler(scheduler: str) -> None:
    """PowerError unless ``scheduler`` is one :func:`run_sessions` knows."""
    if scheduler not in ("processes", "local") and not scheduler.startswith("tcp://"):
        raise PowerError(
            f"scheduler: {scheduler!r}: processes, local (Dask's LocalCluster) or "
            "tcp://HOST:PORT (a Dask scheduler)"
        )


def run_sessions(
    spec: PowerSpec,
    cache: SessionCache,
    *,
    jobs: int,
    scheduler: str = "processes",
    stream: Any = None,
) -> int:
    """Run every session of ``spec`` not yet in ``cache``; returns how many ran now."""
    check_scheduler(scheduler)
    todo = [j for j in spec.jobs() if j.key not in cache.results]
    total = len(spec.jobs())
    bar = Progress(total, total - len(todo), stream)
    ran = 0

    def done(job: SessionJob, result: dict[str, Any]) -> None:
        nonlocal ran
        if cache.add(job.key, result):
            ran += 1
            bar.step()

    try:
        if not todo:
            return 0
        if scheduler == "processes":
            if jobs == 1:
                for job in todo:
                    done(job, simulate_session(job))
            else:
                _pool_run(todo, jobs, done)
        else:
            _dask_run(todo, jobs, scheduler, done, spec.digest())
    finally:
        bar.close()
    return ran


# --- the power table -----------------------------------------------------------------------------


@dataclass(frozen=True)
class PowerRow:
    n: int
    effect: str
    detected: int
    studies: int
    power: float
    low: float
    high: float


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion ``k / n``."""
    from scipy.stats import beta

    a = 1.0 - level
    low = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return low, high


def power_table(
    spec: PowerSpec, results: Mapping[tuple[int, int], Mapping[str, Any]]
) -> tuple[list[PowerRow], list[dict[str, Any]]]:
    """Power per size and effect, and each simulated study's p-values (for ``studies.csv``)."""
    alpha = spec.analysis.alpha
    per_study: list[dict[str, Any]] = []
    rows: list[PowerRow] = []
    for n in spec.sizes:
        hits = dict.fromkeys(spec.effects, 0)
        for r in range(spec.studies):
            seed = spec.study_seed(r)
            sessions = [results[(seed, i)] for i in range(n)]
            p, used = study_p_values(sessions, spec.protocol)
            per_study.append({"n": n, "study": r, "study_seed": seed, "complete": used, **p})
            for e in spec.effects:
                hits[e] += int(p[e] < alpha)  # nan < alpha is False: no detection
        for e in spec.effects:
            low, high = clopper_pearson(hits[e], spec.studies)
            rows.append(PowerRow(n, e, hits[e], spec.studies, hits[e] / spec.studies, low, high))
    return rows, per_study


def smallest_sizes(rows: Iterable[PowerRow], effects: Sequence[str]) -> dict[str, int | None]:
    """Per effect, the smallest size whose power reaches :data:`TARGET` (None: none does)."""
    out: dict[str, int | None] = dict.fromkeys(effects)
    for row in sorted(rows, key=lambda r: r.n):
        if out[row.effect] is None and row.power >= TARGET:
            out[row.effect] = row.n
    return out


def _test_name(test: str) -> str:
    return {
        "anova_2x2": "2 x 2 repeated-measures ANOVA (haptic x visual)",
        "anova_oneway": "one-way repeated-measures ANOVA (Greenhouse-Geisser)",
        "mixed_model": "linear mixed model y ~ haptic * visual + (1 | subject)",
    }[test]


def write_outputs(
    spec: PowerSpec, rows: list[PowerRow], per_study: list[dict[str, Any]], out: Path
) -> list[Path]:
    """power.md, power.csv, studies.csv and the power curve (power.png, power.pdf) in ``out``."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    a = spec.analysis
    frame = pd.DataFrame([dataclasses.asdict(r) for r in rows])
    files = []
    csv = out / "power.csv"
    frame.to_csv(csv, index=False)
    files.append(csv)
    studies = out / "studies.csv"
    pd.DataFrame(per_study).to_csv(studies, index=False)
    files.append(studies)
    smallest = smallest_sizes(rows, spec.effects)
    pool = spec.population_ref or f"the protocol's ({spec.protocol.population.name})"
    md = [
        f"# Power: protocol {spec.protocol.name}",
        "",
        f"Primary analysis (declared in the protocol): outcome `{a.primary}`, "
        f"{_test_name(a.test)}, alpha = {a.alpha:g}.",
        f"{spec.studies} simulated studies per sample size (seed {spec.seed}; study r is "
        f"`study demo --seed {spec.seed * MAX_STUDIES}+r --subjects n`), synthetic participants "
        f"from {pool}, simulated lab profile `{spec.profile}`. Power: the share of studies "
        "with p < alpha; 95 % Clopper-Pearson interval.",
        "",
        "| n | " + " | ".join(spec.effects) + " |",
        "|---|" + "---|" * len(spec.effects),
    ]
    by = {(r.n, r.effect): r for r in rows}
    for n in spec.sizes:
        cells = [
            f"{by[n, e].power:.2f} [{by[n, e].low:.2f}, {by[n, e].high:.2f}]" for e in spec.effects
        ]
        md.append(f"| {n} | " + " | ".join(cells) + " |")
    md.append("")
    for e in spec.effects:
        m = smallest[e]
        md.append(
            f"- {e}: power {TARGET:g} reached at n = {m}"
            if m is not None
            else f"- {e}: power {TARGET:g} not reached up to n = {max(spec.sizes)}"
        )
    md.append("")
    path = out / "power.md"
    path.write_text("\n".join(md))
    files.append(path)
    files += _figure(spec, rows, out / "power")
    return files


def _figure(spec: PowerSpec, rows: list[PowerRow], stem: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from study.analysis.figures import save

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    step = min((b - a for a, b in zip(spec.sizes, spec.sizes[1:], strict=False)), default=1)
    for k, e in enumerate(spec.effects):
        rs = [r for r in rows if r.effect == e]
        shift = (k - (len(spec.effects) - 1) / 2) * 0.08 * step  # side by side at each n
        ns = [r.n + shift for r in rs]
        power = [r.power for r in rs]
        ax.errorbar(ns, power, yerr=[[r.power - r.low for r in rs], [r.high - r.power for r in rs]],
                    marker="o", capsize=3, label=e)  # fmt: skip
    ax.axhline(TARGET, color="k", lw=0.8, ls="--")
    ax.set_xlabel("participants (n)")
    ax.set_ylabel(f"power (p < {spec.analysis.alpha:g})")
    ax.set_ylim(-0.03, 1.03)  # a power of 0 or 1, and its bar, drawn whole
    ax.set_yticks([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_xticks(list(spec.sizes))
    ax.set_title(
        f"{spec.protocol.name}: {spec.analysis.primary}, {spec.analysis.test} "
        f"({spec.studies} studies per n, 95 % CI)",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, stem)


def summary_lines(spec: PowerSpec, rows: list[PowerRow], files: list[Path]) -> list[str]:
    smallest = smallest_sizes(rows, spec.effects)
    a = spec.analysis
    lines = [
        f"power of {a.test} on {a.primary} at alpha {a.alpha:g}, per n "
        f"(95 % interval over {spec.studies} studies):"
    ]
    for e in spec.effects:
        curve = ", ".join(
            f"{r.n}: {r.power:.2f} [{r.low:.2f}, {r.high:.2f}]" for r in rows if r.effect == e
        )
        m = smallest[e]
        verdict = (
            f"0.8 at n = {m}" if m is not None else f"0.8 not reached by n = {max(spec.sizes)}"
        )
        lines.append(f"  {e:<16} {curve}  ({verdict})")
    lines += [f"wrote {f}" for f in files if f.suffix in (".md", ".csv", ".png")]
    return lines


def cache_path(cache_dir: Path, spec: PowerSpec) -> Path:
    return cache_dir / f"{spec.protocol.name}-{spec.digest()}.jsonl"
