"""Gather a study from its data folder: attempts (from their logs), forms, exclusions, problems.

The data folder is the one ``study run`` writes (see study.session). Each attempt's numbers
come from its MCAP log (study.analysis.extract); its outcome record says only whether it was
measured or practice. A log that cannot be used (unreadable, cut off, changed since it was
recorded, disagreeing with its record) is listed in ``problems`` with its file and reason and
left out; nothing here raises on bad data.

Log summaries are cached under ``<cache>/logs/<sha256>-<code>.npz``, keyed by the log file's
content hash (every log is hashed on every run, so a changed file is never served from the
cache) and by the hash of the code that summarises it (:data:`CACHE_VERSION`), so a summary made
by other code is made again, released version or not.
"""

from __future__ import annotations

import hashlib
import importlib
import re
import threading
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import pandas as pd

from study import __version__
from study.analysis.extract import METRICS, LogSummary, summarize_log
from study.forms import TLX_ITEMS
from study.log import LogError
from study.protocol import attempt_failed
from study.store import StoreError, read, session_holder, sha256_file, unlisted

ATTEMPT_FILE = re.compile(r"attempt-(\d+)\.json")
#: The modules a log's summary comes from (study.analysis.extract and what it uses to read and
#: measure a log).
SUMMARY_MODULES = (
    "study.analysis.extract",
    "controller.metrics",
    "devices.sim.profiles",
    "study.log",
    "study.logread",
)


def fork_is_safe() -> bool:
    """Whether this process may fork its worker pools: only while it runs no other thread. A
    thread holding a lock when the process forks leaves the child waiting on it for ever (as a
    test runner's or a notebook's threads can); with any, the work is done in this process."""
    return threading.active_count() == 1


def code_hash(paths: list[Path]) -> str:
    """The sha256 of these source files' names and contents, in the order given."""
    h = hashlib.sha256()
    for path in paths:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _summary_code() -> str:
    paths = [Path(str(importlib.import_module(name).__file__)) for name in SUMMARY_MODULES]
    return code_hash(paths)[:16]


#: Cached summaries are only reused by the same extraction code: the package's version and the
#: hash of :data:`SUMMARY_MODULES` (before it, a number bumped by hand).
CACHE_VERSION = f"{__version__}-{_summary_code()}"
HAPTIC = {"NH/NV": False, "H/NV": True, "NH/V": False, "H/V": True}
VISUAL = {"NH/NV": False, "H/NV": False, "NH/V": True, "H/V": True}


@dataclass
class Problem:
    """A file left out of the analysis, and why."""

    path: str
    reason: str


@dataclass
class Study:
    """Everything the report uses."""

    data: Path
    attempts: pd.DataFrame  #: one row per attempt (every outcome), metrics from its log
    tlx: pd.DataFrame  #: one row per NASA-TLX form
    survey: pd.DataFrame  #: one row per subject and condition
    subjects: list[str]
    exclusions: dict[str, str]  #: subject -> recorded reason
    problems: list[Problem] = field(default_factory=list)
    #: files on disk the subject's manifest does not list, or whose bytes changed since listed
    manifest: list[Problem] = field(default_factory=list)
    missing_forms: list[str] = field(default_factory=list)
    summaries: dict[str, LogSummary] = field(default_factory=dict)  #: log sha256 -> summary
    hashes: dict[str, str] = field(default_factory=dict)  #: input file -> sha256
    #: subject -> (protocol name, SHA-256 of the protocol file) its plan was made with
    planned_with: dict[str, tuple[str, str]] = field(default_factory=dict)
    #: subject -> its answers to the demographics form at registration (those who filled it)
    demographics: dict[str, dict[str, str]] = field(default_factory=dict)
    cache_hits: int = 0
    cache_misses: int = 0

    @property
    def protocol_sha256(self) -> dict[str, set[str]]:
        """Protocol name -> the SHA-256 of the protocol files its subjects were planned with."""
        out: dict[str, set[str]] = {}
        for name, sha in self.planned_with.values():
            out.setdefault(name, set()).add(sha)
        return out


def _summarize_job(args: tuple[str, str]) -> tuple[str, str | None]:
    """Summarise a log into the cache; (sha, error or None)."""
    path, out = args
    try:
        summary = summarize_log(Path(path))
    except LogError as exc:
        return path, str(exc)
    except Exception as exc:  # any unreadable file is a listed problem, never a crash
        return path, f"unreadable ({type(exc).__name__}: {exc})"
    summary.to_npz(Path(out))
    return path, None


def _forms_of(
    protocol: str, known: dict[str, tuple[bool, bool] | None]
) -> tuple[bool, bool] | None:
    """(TLX, survey) asked by the named protocol, or None if it cannot be loaded here."""
    if protocol not in known:
        from study.protocol import ProtocolError, load_protocol

        try:
            p = load_protocol(protocol)
            known[protocol] = (p.tlx, p.survey)
        except (ProtocolError, OSError):
            known[protocol] = None
    return known[protocol]


def _rel(data: Path, path: Path) -> str:
    try:
        return str(path.relative_to(data))
    except ValueError:
        return str(path)


def _bad_tlx(rec: dict[str, Any]) -> str | None:
    """Why a NASA-TLX record cannot be used: a rating missing, not a whole number on the form's
    5-point grid from 0 to 100, or a stored raw score that is not the ratings' mean (the score is
    recomputed from the ratings, never taken from the record)."""
    ratings = rec.get("ratings")
    if not isinstance(ratings, dict):
        return "not a NASA-TLX record"
    for key, *_ in TLX_ITEMS:
        v = ratings.get(key)
        if isinstance(v, bool) or not isinstance(v, int):
            return f"rating {key}: must be a whole number, got {v!r}"
        if not 0 <= v <= 100 or v % 5:
            return f"rating {key}: must be 0-100 in steps of 5 (the form's), got {v}"
    raw = sum(ratings[k] for k, *_ in TLX_ITEMS) / len(TLX_ITEMS)
    stored = rec.get("raw_score")
    if stored is not None and (
        isinstance(stored, bool)
        or not isinstance(stored, int | float)
        or abs(float(stored) - raw) > 1e-9
    ):
        return f"raw score {stored!r} is not the mean of its ratings ({raw:.2f})"
    return None


def collect(data: Path, cache: Path | None = None, jobs: int = 2) -> Study:
    """Read the study in ``data``; summaries cached in ``cache`` (none: always recomputed)."""
    problems: list[Problem] = []
    hashes: dict[str, str] = {}
    subjects = sorted(p.parent.name for p in data.glob("*/subject.json")) if data.is_dir() else []
    exclusions: dict[str, str] = {}
    planned_with: dict[str, tuple[str, str]] = {}
    demographics: dict[str, dict[str, str]] = {}
    attempts: list[dict[str, Any]] = []
    tlx_rows: list[dict[str, Any]] = []
    survey_rows: list[dict[str, Any]] = []
    missing: list[str] = []
    pending: dict[str, dict[str, Any]] = {}  # log path -> attempt row waiting for its summary
    forms_cache: dict[str, tuple[bool, bool] | None] = {}

    def load(path: Path) -> Any:
        try:
            value = read(path)
            hashes[_rel(data, path)] = sha256_file(path)
            return value
        except StoreError as exc:
            problems.append(Problem(_rel(data, path), str(exc).split(": ", 1)[-1]))
            return None

    from study.subjects import SubjectError, consent_record

    for sid in list(subjects):
        sdir = data / sid
        try:
            registered = consent_record(data, sid)
        except SubjectError as exc:  # no consent on record: none of the subject's data is used
            problems.append(Problem(f"{sid}/subject.json", str(exc).split(": ", 1)[-1]))
            subjects.remove(sid)
            continue
        answers = registered.get("demographics")
        if isinstance(answers, dict) and answers:
            demographics[sid] = {str(k): str(v) for k, v in answers.items()}
        plan = load(sdir / "plan.json") if (sdir / "plan.json").exists() else None
        excl = sdir / "exclusion.json"
        if excl.exists():
            rec = load(excl)
            if isinstance(rec, dict):
                exclusions[sid] = str(rec.get("reason", ""))
        protocol = plan.get("protocol", "") if isinstance(plan, dict) else ""
        if isinstance(plan, dict) and isinstance(plan.get("protocol_sha256"), str):
            planned_with[sid] = (protocol, plan["protocol_sha256"])
        order = plan.get("order", []) if isinstance(plan, dict) else []
        for rec_path in sorted(sdir.glob("*/attempt-*.json")):
            if not ATTEMPT_FILE.fullmatch(rec_path.name):
                continue
            rec = load(rec_path)
            if not isinstance(rec, dict) or "condition" not in rec:
                if rec is not None:
                    problems.append(Problem(_rel(data, rec_path), "not an attempt record"))
                continue
            cond = str(rec["condition"])
            row: dict[str, Any] = {
                "subject": sid,
                "protocol": protocol,
                #: the protocol file's SHA-256 the subject was planned with ("": no plan)
                "protocol_sha256": planned_with.get(sid, ("", ""))[1],
                "condition": cond,
                "haptic": HAPTIC.get(cond),
                "visual": VISUAL.get(cond),
                "position": order.index(cond) + 1 if cond in order else None,
                "attempt": int(rec.get("attempt", 0)),
                "outcome": rec.get("outcome"),
                "counts": rec.get("counts"),
                "failed": attempt_failed(rec),
                "reason": rec.get("reason", ""),
                "time_s": rec.get("time_s"),
                "synthetic": bool(rec.get("synthetic", False)),
                "operator": str(rec.get("operator", "synthetic participant")),
                "haptic_display": str(rec.get("haptic_display", "device")),
                "log": _rel(data, rec_path.with_name(str(rec.get("log", "")))),
                "kh": None,
                "lab": "",
                "course_sha256": "",
                "line2_s": None,
                "segment": None,
            }
            attempts.append(row)
            if rec.get("outcome") == "aborted":
                continue  # practice by definition; its log (if any) is not analysed
            log = rec_path.with_name(str(rec.get("log", "")))
            if not log.is_file():
                problems.append(Problem(row["log"], "log file missing"))
                row["usable"] = False
                continue
            sha = sha256_file(log)
            hashes[row["log"]] = sha
            if rec.get("log_sha256") and rec["log_sha256"] != sha:
                problems.append(Problem(row["log"], "changed since it was recorded (SHA-256)"))
                row["usable"] = False
                continue
            row["sha256"] = sha
            pending[str(log)] = row
        for tlx_path in sorted(sdir.glob("tlx-*.json")):
            rec = load(tlx_path)
            if not isinstance(rec, dict) or "ratings" not in rec:
                if rec is not None:
                    problems.append(Problem(_rel(data, tlx_path), "not a NASA-TLX record"))
                continue
            ratings = rec["ratings"]
            why = _bad_tlx(rec)
            if why is not None:
                problems.append(Problem(_rel(data, tlx_path), why))
                continue
            tlx_rows.append(
                {
                    "subject": sid,
                    "condition": rec.get("condition"),
                    **{k: ratings.get(k) for k, *_ in TLX_ITEMS},
                    "raw": sum(ratings[k] for k, *_ in TLX_ITEMS) / len(TLX_ITEMS),  # recomputed
                    "weighted": rec.get("weighted_score"),
                    "performance_index": rec.get("performance_index"),
                    "failures": rec.get("failures"),
                    "ultimate_failure": rec.get("ultimate_failure"),
                    "synthetic": bool(rec.get("synthetic", False)),
                }
            )
        sv = sdir / "survey.json"
        if sv.exists():
            rec = load(sv)
            if isinstance(rec, dict) and isinstance(rec.get("answers"), dict):
                for cond, ans in rec["answers"].items():
                    survey_rows.append({"subject": sid, "condition": cond, **ans})
            elif rec is not None:
                problems.append(Problem(_rel(data, sv), "not a survey record"))
        done = {
            r["condition"] for r in attempts if r["subject"] == sid and r["outcome"] != "aborted"
        }
        have = {r["condition"] for r in tlx_rows if r["subject"] == sid}
        forms = _forms_of(protocol, forms_cache)
        tlx_used, survey_used = forms if forms is not None else (bool(have), sv.exists())
        if tlx_used:
            missing += [f"{sid}: NASA-TLX for {c}" for c in order if c in done and c not in have]
        if survey_used and order and len(done) == len(order) and not sv.exists():
            missing.append(f"{sid}: survey")

    summaries: dict[str, LogSummary] = {}
    hits = misses = 0
    todo: list[tuple[str, str]] = []
    tmpdir: Path | None = None
    if cache is not None:
        (cache / "logs").mkdir(parents=True, exist_ok=True)
    else:
        import tempfile

        tmpdir = Path(tempfile.mkdtemp(prefix="study-report-"))
    store = (cache / "logs") if cache is not None else tmpdir
    assert store is not None
    for path, row in pending.items():
        npz = store / f"{row['sha256']}-{CACHE_VERSION}.npz"
        if npz.exists():
            hits += 1
        else:
            todo.append((path, str(npz)))
    errors: dict[str, str] = {}
    if todo:
        misses = len(todo)
        if jobs > 1 and len(todo) > 1 and fork_is_safe():
            with get_context("fork").Pool(min(jobs, len(todo))) as pool:
                results = pool.map(_summarize_job, todo, chunksize=1)
        else:
            results = [_summarize_job(a) for a in todo]
        errors = {p: e for p, e in results if e is not None}
    for path, row in pending.items():
        if path in errors:
            problems.append(Problem(row["log"], errors[path]))
            row["usable"] = False
            continue
        npz = store / f"{row['sha256']}-{CACHE_VERSION}.npz"
        try:
            s = LogSummary.from_npz(npz)
        except (OSError, ValueError, KeyError):  # a damaged cache entry: recompute
            npz.unlink(missing_ok=True)
            _, err = _summarize_job((path, str(npz)))
            if err is not None:
                problems.append(Problem(row["log"], err))
                row["usable"] = False
                continue
            s = LogSummary.from_npz(npz)
        m = s.meta
        # a session's log names its subject, condition and attempt (older logs, without a
        # protocol in their metadata, are taken to be what their record says)
        if m["protocol"] and (m["subject"], m["condition"], m["attempt"]) != (
            row["subject"],
            row["condition"],
            row["attempt"],
        ):
            problems.append(
                Problem(
                    row["log"],
                    (
                        f"belongs to {m['subject']} {m['condition']} attempt {m['attempt']}, "
                        "not to the record beside it"
                    ),
                )
            )
            row["usable"] = False
            continue
        if s.outcome != row["outcome"]:
            problems.append(
                Problem(
                    row["log"],
                    (f"log ends with {s.outcome!r} but its record says {row['outcome']!r}"),
                )
            )
            row["usable"] = False
            continue
        row.update(s.metrics)
        row.update(
            {
                "time_s": s.time_s,
                "line2_s": s.line2_s,
                "segment": s.segment,
                "kh": m["kh"],
                "lab": m.get("lab", ""),
                "course_sha256": m.get("course_sha256", ""),
                "usable": True,
            }
        )
        summaries[row["sha256"]] = s
    if tmpdir is not None:
        import shutil

        shutil.rmtree(tmpdir, ignore_errors=True)

    columns = [
        "subject",
        "protocol",
        "protocol_sha256",
        "condition",
        "haptic",
        "visual",
        "position",
        "attempt",
        "outcome",
        "counts",
        "failed",
        "reason",
        "time_s",
        "line2_s",
        "segment",
        "kh",
        "lab",
        "course_sha256",
        "synthetic",
        "operator",
        "haptic_display",
        "log",
        "sha256",
        "usable",
        *METRICS,
    ]
    frame = pd.DataFrame(attempts, columns=columns)
    frame["excluded"] = frame["subject"].isin(list(exclusions))
    frame["measured"] = (
        (frame["counts"] == "measured") & (frame["outcome"] == "success") & frame["usable"].eq(True)
    )
    tlx_cols = [
        "subject",
        "condition",
        *(k for k, *_ in TLX_ITEMS),
        "raw",
        "weighted",
        "performance_index",
        "failures",
        "ultimate_failure",
        "synthetic",
    ]
    manifest = []
    for sid in subjects:
        prefix = f"{sid}/"
        known = {k[len(prefix) :]: v for k, v in hashes.items() if k.startswith(prefix)}
        missing_files, changed = unlisted(data / sid, known)
        running = session_holder(data / sid)
        if running is not None:  # the file it is writing is not listed yet: no alarm for it
            missing_files = []
            manifest.append(Problem(sid, f"a session is running ({running}): the files it has "
                                         "not listed yet are not checked"))  # fmt: skip
        manifest += [Problem(prefix + f, "not in the subject's manifest") for f in missing_files]
        manifest += [
            Problem(prefix + f, "changed or gone since the manifest listed it") for f in changed
        ]
    return Study(
        data=data,
        manifest=manifest,
        attempts=frame,
        tlx=pd.DataFrame(tlx_rows, columns=tlx_cols),
        survey=pd.DataFrame(
            survey_rows, columns=["subject", "condition", "satisfaction", "helpfulness"]
        ),
        subjects=subjects,
        exclusions=exclusions,
        problems=problems,
        missing_forms=missing,
        summaries=summaries,
        hashes=hashes,
        planned_with=planned_with,
        demographics=demographics,
        cache_hits=hits,
        cache_misses=misses,
    )
