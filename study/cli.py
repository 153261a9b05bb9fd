"""The ``study`` command line."""

from __future__ import annotations

import contextlib
import inspect
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
import typer.core
from typer.exceptions import TyperException

from study import __version__
from study.interrupts import keep_lost_interrupts

if TYPE_CHECKING:
    from study.analysis.collect import Study

app = typer.Typer(
    name="study",
    help="Run, log and analyse human-subject studies of semi-autonomous teleoperation.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)


def _flag_type(self: typer.core.TyperOption, ctx: typer.Context) -> str | None:
    """A flag takes no value, so its help shows no type (typer shows ``<bool>``)."""
    return None if self.is_flag else _value_type(self, ctx)


_value_type = typer.core.TyperOption.display_type_rich
typer.core.TyperOption.display_type_rich = _flag_type  # type: ignore[method-assign,assignment]


def _condition(value: str | None) -> str | None:
    """A condition option: one of the four (any case), else a usage error (exit 2)."""
    from study.protocol import CONDITION_NAMES

    if value is not None and value.strip().upper() not in CONDITION_NAMES:
        raise typer.BadParameter(f"must be one of {', '.join(CONDITION_NAMES)}, got {value!r}")
    return value


def _positive(value: float) -> float:
    if not value > 0:
        raise typer.BadParameter(f"must be > 0, got {value:g}")
    return value


def _profile(value: str) -> str:
    from devices.sim.profiles import PROFILES

    if value not in PROFILES:
        raise typer.BadParameter(f"must be one of {', '.join(sorted(PROFILES))}, got {value!r}")
    return value


def _version(value: bool) -> None:
    if value:
        typer.echo(f"teleop-study {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Run, log and analyse human-subject studies of semi-autonomous teleoperation."""


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=1)


#: Whether the command has said why it stopped with status 130 (:func:`_stopped`).
_said_stop = False


def _stopped(message: str) -> typer.Exit:
    """Say why the command stops (interrupted, a form left) and exit with status 130; the entry
    point then says nothing more."""
    global _said_stop
    typer.echo(message, err=True)
    _said_stop = True
    return typer.Exit(code=130)


#: Every command that takes one subject takes it either way: ``study plan A`` or, as ``study run``
#: is usually typed, ``study plan --subject A``.
SubjectArgument = Annotated[
    str | None,
    typer.Argument(help="A registered subject (or --subject).", show_default=False),
]
SubjectFlag = Annotated[
    str | None,
    typer.Option("--subject", help="The subject, as an option instead.", show_default=False),
]


class _SubjectUsage(typer.BadParameter):
    """A usage error (exit code 2) in its own words, without "Invalid value"."""

    def format_message(self) -> str:
        return self.message


def _the_subject(given: str | None, flag: str | None, command: str) -> str:
    """The one subject named as the argument or with ``--subject``; a usage error otherwise."""
    if given is not None and flag is not None and given != flag:
        raise _SubjectUsage(f"two subjects, {given} and --subject {flag}: name one")
    subject = given if given is not None else flag
    if subject is None:
        raise _SubjectUsage(f"which subject? study {command} A (or --subject A)")
    return subject


@app.command("closed-loop")
def closed_loop_example(
    *,
    seconds: Annotated[
        float, typer.Option(help="Length of the run, s.", callback=_positive, max=3600)
    ] = 30.0,
    degrade_at: Annotated[
        float, typer.Option(help="Time the tracking gain starts to degrade, s.", min=0)
    ] = 15.0,
    kh: Annotated[float, typer.Option(help="Haptic gain of eq 24, N/m.", min=0, max=1000)] = 52.0,
) -> None:
    """Drive the seed's controller on the exact kinematics and print Table 1 metrics."""
    from study.demo import format_demo, run_demo

    try:
        result = run_demo(seconds, degrade_at, kh)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    typer.echo(format_demo(result))


@app.command()
def demo(
    *,
    subjects: Annotated[int, typer.Option(help="Synthetic participants.", min=1)] = 7,
    seed: Annotated[int, typer.Option(help="Seed of the synthetic study.", min=0)] = 1,
    protocol: ProtocolOption = "paper",
    jobs: Annotated[int, typer.Option(help="Sessions run at once (processes).", min=1)] = 2,
    data: DataOption = Path("data"),
    reports: ReportsOption = Path("reports"),
    rig: RigOption = "sim-lab",
) -> None:
    """Run a whole synthetic study on the simulated lab into --data (resumes if interrupted),
    then write its report into --reports."""
    from study.demo import DemoError, run_synthetic_study
    from study.log import LogError
    from study.protocol import ProtocolError, load_protocol
    from study.rig import RigError, load_rig
    from study.store import StoreError
    from study.subjects import SubjectError

    try:
        proto = load_protocol(protocol)
        the_rig = load_rig(rig)
        if subjects < 1 or jobs < 1 or seed < 0:
            raise SubjectError("subjects and jobs: must be >= 1; seed: must be >= 0")
        with _terminate_as_interrupt():
            lines = run_synthetic_study(data, proto, subjects, seed, jobs, the_rig)
    except KeyboardInterrupt:
        again = _resume_command(["demo", "--subjects", str(subjects), "--seed", str(seed)],
                                protocol, rig, data)  # fmt: skip
        raise _stopped(f"error: interrupted; '{again}' resumes") from None
    except (ProtocolError, SubjectError, StoreError, LogError, RigError, DemoError) as exc:
        raise _fail(str(exc)) from None
    typer.echo("\n".join(lines))
    study = _report(data, reports, jobs)
    if study is not None:
        _against_the_seed(study, data)


def _against_the_seed(study: Study, data: Path) -> None:
    """A line per protocol: how close its table comes to the seed's (``study compare`` prints
    every cell), from the study the report has just read."""
    from study.analysis.against import against_the_seed, sides_of

    for pair in against_the_seed(sides_of(study, data)):
        c = pair.comparison
        held = sum(ok is True for _, ok in c.orderings)
        typer.echo(
            f"{pair.ours.protocol}: against the seed's Table {pair.ours.which}, {c.within} of "
            f"{len(c.cells)} cells within +-30 %, {held} of {len(c.orderings)} orderings it "
            f"states hold (every cell: study compare --data {data})"
        )


def _report(
    data: Path, reports: Path, jobs: int, cache: bool = True, figures: bool = True
) -> Study | None:
    """Write the report and print its lines; the study it read."""
    from study.analysis.report import write_report

    try:
        result = write_report(data, reports, jobs=jobs, cache=cache, figures=figures)
    except OSError as exc:
        raise _fail(f"{exc.filename or reports}: {exc.strerror}") from None
    typer.echo("\n".join(result.lines))
    return result.study


_CPUS = os.cpu_count() or 1


@app.command()
def power(
    *,
    protocol: ProtocolOption = "paper",
    subjects: Annotated[
        str, typer.Option(help="Sample sizes: first:last:step (4:20:2), first:last or 4,6,8.")
    ] = "4:20:2",
    studies: Annotated[int, typer.Option(help="Simulated studies per sample size.")] = 200,
    seed: Annotated[int, typer.Option(help="Seed of the power run.")] = 1,
    population: Annotated[
        Path | None,
        typer.Option(
            help="Participant pool file (e.g. fitted to pilot data) instead of the protocol's."
        ),
    ] = None,
    jobs: Annotated[int, typer.Option(help="Sessions run at once (workers).")] = _CPUS,
    scheduler: Annotated[
        str,
        typer.Option(
            help="Where the sessions run: processes (a local pool), local (Dask's "
            "LocalCluster) or tcp://HOST:8786 (an existing Dask scheduler)."
        ),
    ] = "processes",
    data: DataOption = Path("data"),
    reports: ReportsOption = Path("reports"),
    rig: Annotated[
        str,
        typer.Option(
            help="A simulated rig with synthetic participants (a file or a name in "
            "protocols/rigs), whose lab every session runs on."
        ),
    ] = "sim-lab",
) -> None:
    """How many participants the study needs: simulate --studies whole synthetic studies per
    sample size, run the protocol's primary analysis on each and report the power of each
    effect (--reports/power/PROTOCOL: power.md, power.csv, studies.csv, power.png). Every
    session is kept under --data/power, so an interrupted run resumes."""
    from study.population import PopulationError
    from study.power import (
        PowerError,
        SessionCache,
        cache_path,
        check_scheduler,
        make_spec,
        power_table,
        run_sessions,
        summary_lines,
        write_outputs,
    )
    from study.protocol import ProtocolError
    from study.rig import RigError

    try:
        if jobs < 1:
            raise PowerError(f"jobs: must be >= 1, got {jobs}")
        check_scheduler(scheduler)
        spec = make_spec(
            protocol, subjects, studies, seed, None if population is None else str(population), rig
        )
        cache = SessionCache(cache_path(data / "power", spec))
        with _terminate_as_interrupt():
            ran = run_sessions(spec, cache, jobs=jobs, scheduler=scheduler)
        rows, per_study = power_table(spec, cache.results)
        files = write_outputs(spec, rows, per_study, reports / "power" / spec.protocol.name)
    except KeyboardInterrupt:
        raise _stopped(
            "error: interrupted; the sessions finished so far are kept: run the same command "
            "to resume"
        ) from None
    except (PowerError, ProtocolError, PopulationError, RigError) as exc:
        raise _fail(str(exc)) from None
    except OSError as exc:
        raise _fail(f"{exc.filename or data}: {exc.strerror}") from None
    total = len(spec.jobs())
    typer.echo(f"{total} sessions ({ran} simulated now, {total - ran} kept from before)")
    typer.echo("\n".join(summary_lines(spec, rows, files)))


def _sessions_in(data: Path) -> None:
    """Fail in one line unless ``data`` is a folder holding at least one subject's session (a
    report or export of nothing is a wrong folder, not an empty study)."""
    if not data.is_dir():
        raise _fail(f"{data}: no such data folder")
    if not any(data.glob("*/subject.json")):
        raise _fail(
            f"{data}: no sessions in this folder (a subject's folder holds subject.json; "
            "'study run' or 'study demo' records them)"
        )


@app.command()
def report(
    *,
    data: DataOption = Path("data"),
    reports: ReportsOption = Path("reports"),
    jobs: Annotated[int, typer.Option(help="Processes for reading logs and drawing.", min=1)] = 2,
    cache: Annotated[bool, typer.Option(help="Reuse what an unchanged file gave before.")] = True,
    figures: Annotated[bool, typer.Option(help="Draw the figures.")] = True,
) -> None:
    """Tables 1/2, NASA-TLX and survey results, statistics and figures from --data's logs and
    forms alone, into --reports (report.md and one folder per protocol)."""
    _sessions_in(data)
    if jobs < 1:
        raise _fail("jobs: must be >= 1")
    _report(data, reports, jobs, cache, figures)


@app.command()
def export(
    *,
    out: Annotated[Path, typer.Option(help="Output file: .csv or .parquet.")],
    data: DataOption = Path("data"),
    reports: ReportsOption = Path("reports"),
) -> None:
    """One tidy row per attempt: every metric, outcome and form answer."""
    if out.suffix not in (".csv", ".parquet"):
        raise _fail(f"out: must end in .csv or .parquet, got {out.name!r}")
    _sessions_in(data)
    from study.analysis.report import export as export_rows  # once the arguments are good

    try:
        n = export_rows(data, out, reports)
    except OSError as exc:
        raise _fail(f"{exc.filename or out}: {exc.strerror}") from None
    except ImportError as exc:
        raise _fail(
            f"a .parquet needs pyarrow ({exc}): pip install 'teleop-study[parquet]', "
            "or write a .csv"
        ) from None
    typer.echo(f"{out}: {n} attempts")


@app.command()
def compare(
    *,
    data: DataOption = Path("data"),
    against: Annotated[
        str,
        typer.Option(
            help="The reference: seed (the seed paper's Tables 1 and 2), another study's data "
            "folder (a pilot with people, say; a folder named seed is ./seed), or a table's .csv "
            "in the report's format (one printed elsewhere)."
        ),
    ] = "seed",
    tolerance: Annotated[
        float, typer.Option(help="A cell is within when its ratio to the reference's is 1 +- this.")
    ] = 0.30,
    out: Annotated[Path | None, typer.Option(help="Also write every compared cell (.csv).")] = None,
    reports: Annotated[
        Path,
        typer.Option(
            help="--data's report folder: its cache of the logs' summaries is used if it has one.",
            callback=_folder,
        ),
    ] = Path("reports"),
    jobs: Annotated[int, typer.Option(help="Processes for reading logs.", min=1)] = 2,
) -> None:
    """Each protocol's table in --data beside the seed's, another study's or a printed one:
    every cell's ratio, the cells within +-tolerance, and the orderings (the seed's, or the
    reference's own)."""
    if out is not None and out.suffix != ".csv":
        raise _fail(f"out: must end in .csv, got {out.name!r}")
    _sessions_in(data)
    reference = None if against == "seed" else Path(against)
    if reference is not None:
        if reference.is_file():
            if reference.suffix != ".csv":
                raise _fail(f"against: {reference} is a file, not a folder or a table's .csv")
        elif reference.exists() and not reference.is_dir():
            raise _fail(f"against: {reference} is neither a folder nor a file")
        else:
            _sessions_in(reference)
    # the analysis is imported once the arguments are known good (pandas alone takes 0.6 s)
    from study.analysis.against import CompareError, cells_frame, compare_studies
    from study.store import replace_whole

    try:
        cache = reports / ".cache"
        pairs, notes = compare_studies(
            data, reference, tolerance, jobs, cache if cache.is_dir() else None
        )
    except CompareError as exc:
        raise _fail(str(exc)) from None
    for i, pair in enumerate(pairs):
        typer.echo(("\n" if i else "") + "\n".join(pair.lines()))
    for note in notes:
        typer.echo(f"note: {note}")
    if out is not None:
        frame = cells_frame(pairs)
        try:
            replace_whole(out, lambda tmp: frame.to_csv(tmp, index=False))
        except OSError as exc:
            raise _fail(f"{exc.filename or out}: {exc.strerror}") from None
        typer.echo(f"{out}: {len(frame)} cells")


@app.command()
def exclude(
    subject: SubjectArgument = None,
    *,
    subject_flag: SubjectFlag = None,
    reason: Annotated[str, typer.Option(help="Why (recorded, shown in every report).")],
    data: DataOption = Path("data"),
) -> None:
    """Leave a subject out of the analysis, with a recorded reason (the data are kept)."""
    subject = _the_subject(subject, subject_flag, "exclude")
    from study.store import StoreError
    from study.subjects import SubjectError, exclude_subject

    try:
        path = exclude_subject(data, subject, reason)
    except (SubjectError, StoreError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"{subject} excluded from the analysis: {path}")


@app.command()
def sim(
    *,
    condition: Annotated[
        str, typer.Option(help="NH/NV, H/NV, NH/V or H/V.", callback=_condition)
    ] = "H/V",
    seed: Annotated[int, typer.Option(help="Seed of the simulated study.", min=0)] = 1,
    profile: Annotated[
        str, typer.Option(help="Simulated hardware: lab or ideal.", callback=_profile)
    ] = "lab",
    participant: Annotated[int, typer.Option(help="Synthetic participant number.", min=1)] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    out: Annotated[
        Path | None, typer.Option(help="Record the trial to this MCAP file (never overwritten).")
    ] = None,
    live: LiveOption = False,
    live_port: LivePortOption = 8765,
) -> None:
    """Run one trial on the simulated lab and print its outcome and Table 1 metrics (with
    --live, in real time, served to the Foxglove app as it runs)."""
    from study.course import CourseError
    from study.log import LogError
    from study.sim import format_text, report, simulate, to_json
    from study.trial import TrialError

    try:
        with _live_view(live, live_port) as view, _terminate_as_interrupt():
            setup, result = simulate(condition, seed, profile, participant, out, view)
    except (TrialError, CourseError, LogError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(to_json(report(setup, result)) if as_json else format_text(setup, result))


@app.command()
def recover(
    file: Annotated[Path, typer.Argument(help="An MCAP log cut off by a crash.")],
    *,
    out: Annotated[
        Path | None, typer.Option(help="Where to write (default FILE.recovered.mcap).")
    ] = None,
) -> None:
    """Rewrite a log cut off by a crash into a complete, indexed file."""
    from study.log import LogError
    from study.record import recover as do_recover

    try:
        dst, count = do_recover(file, out)
    except LogError as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"recovered {count} messages into {dst}")


@app.command()
def replay(
    file: Annotated[Path, typer.Argument(help="A trial log (MCAP).")],
    *,
    verify: Annotated[
        bool,
        typer.Option(
            "--verify", help="Re-run the recorded inputs and compare; exit 1 on any difference."
        ),
    ] = False,
    out: Annotated[
        Path | None, typer.Option(help="Render to this .mp4 or .gif instead of a window.")
    ] = None,
    speed: Annotated[
        float, typer.Option(help="Trial seconds per second of playback.", callback=_positive)
    ] = 2.0,
    fps: Annotated[
        float, typer.Option(help="Frames per second of a rendered video.", min=1, max=120)
    ] = 15.0,
    info: Annotated[
        bool,
        typer.Option(
            "--info",
            help="Print what the log says of its trial (outcome, settings, a synthetic "
            "participant's parameters) instead of showing it.",
        ),
    ] = False,
) -> None:
    """Look at a logged trial (window, or --out video), or prove it complete with --verify."""
    from study.log import LogError
    from study.record import verify as do_verify

    if info:
        from study.replay import describe

        try:
            typer.echo("\n".join([str(file), *describe(file)]))
        except LogError as exc:
            raise _fail(str(exc)) from None
        return
    if not verify:
        from study.replay import render, show

        try:
            if out is None:
                show(file, speed)
            else:
                frames = render(file, out, fps=fps, speed=speed)
                typer.echo(f"wrote {out} ({frames} frames)")
        except LogError as exc:
            raise _fail(str(exc)) from None
        return
    try:
        v = do_verify(file)
    except LogError as exc:
        raise _fail(str(exc)) from None
    traj = "n/a (hardware)" if v.max_trajectory_diff is None else f"{v.max_trajectory_diff:.3g}"
    typer.echo(
        f"{file}: {v.kind} log, {v.steps} controller steps re-run ({v.verified_s:.2f} s), "
        f"{len(v.compared)} channels compared; largest difference: trajectory {traj}, "
        f"controller outputs {v.max_command_diff:.3g}"
    )
    for problem in v.problems:
        typer.echo(f"  {problem}")
    if not v.ok:
        why = v.problems[0] if v.problems else "it does not reproduce"
        typer.echo(f"error: not verified: {why}", err=True)
        raise typer.Exit(code=1)
    typer.echo("verified: identical")


subjects_app = typer.Typer(
    help="Register participants (pseudonymous IDs only).", no_args_is_help=True
)
app.add_typer(subjects_app, name="subjects")


def _folder(value: Path) -> Path:
    """A folder option: it may not exist yet, but must not be a file."""
    if value.exists() and not value.is_dir():
        raise typer.BadParameter(f"{value} is a file, not a folder")
    return value


DataOption = Annotated[
    Path, typer.Option("--data", help="Folder of session data.", callback=_folder)
]
ProtocolOption = Annotated[
    str, typer.Option(help="Protocol: a file, or a name in protocols/ (paper, performance, pilot).")
]
ReportsOption = Annotated[
    Path, typer.Option("--reports", help="Folder for the report.", callback=_folder)
]
LiveOption = Annotated[
    bool,
    typer.Option(
        "--live", help="Serve the running trial to the Foxglove app (ws://localhost:PORT)."
    ),
]
LivePortOption = Annotated[
    int, typer.Option("--live-port", help="Port of the live view.", min=0, max=65535)
]


@contextlib.contextmanager
def _live_view(enabled: bool, port: int) -> Iterator[Any]:
    """The Foxglove live view for the command's trials, or None without ``--live``."""
    if not enabled:
        yield None
        return
    from study.live import LiveError, LiveView

    try:
        view = LiveView(port)
    except LiveError as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"live: open {view.url} in the Foxglove app (Open connection, Foxglove WebSocket)")
    try:
        yield view
    finally:
        view.close()


RigOption = Annotated[
    str, typer.Option(help="Rig: a file, or a name in protocols/rigs (sim-lab, sim-person, ...).")
]


def _left_form() -> typer.Exit:
    return _stopped("error: left the form; nothing was saved")


@subjects_app.command("add")
def subjects_add(
    subject: Annotated[
        str, typer.Argument(help="Pseudonymous ID: letters, digits, - and _ (never a name).")
    ],
    *,
    consent_given: Annotated[
        bool, typer.Option("--consent-given", help="Informed consent was given (required).")
    ] = False,
    consent_form: Annotated[str, typer.Option(help="Version of the consent form signed.")] = "",
    consent_date: Annotated[
        str | None, typer.Option(help="Date of consent, YYYY-MM-DD (today).")
    ] = None,
    protocol: Annotated[
        str, typer.Option(help="Protocol (does it ask for demographics?).")
    ] = "paper",
    demographics: Annotated[
        bool | None,
        typer.Option(
            "--demographics/--no-demographics",
            help="Ask the demographics form (default: as the protocol says).",
        ),
    ] = None,
    data: DataOption = Path("data"),
) -> None:
    """Register a subject with the record that informed consent was given."""
    from study.forms import DEMOGRAPHICS, FormAborted, Terminal, run_form
    from study.protocol import ProtocolError, load_protocol
    from study.subjects import SubjectError, add_subject, check_registration

    answers = None
    try:
        ask = load_protocol(protocol).demographics if demographics is None else demographics
        check_registration(data, subject, consent_given, consent_form, consent_date)
        if ask:
            if not sys.stdin.isatty():
                raise SubjectError(
                    "demographics: the protocol asks for the form; "
                    "run in a terminal or pass --no-demographics"
                )
            with Terminal() as term:
                answers = run_form(term, f"About you (subject {subject})", DEMOGRAPHICS)
        rec = add_subject(
            data,
            subject,
            consent_given=consent_given,
            form_version=consent_form,
            date=consent_date,
            demographics=answers,
        )
    except FormAborted:
        raise _left_form() from None
    except (SubjectError, ProtocolError) as exc:
        raise _fail(str(exc)) from None
    consent = rec["consent"]
    line = f"consent {consent['date']}, form {consent['form_version']}"
    typer.echo(f"registered {rec['id']} ({line})")


@subjects_app.command("list")
def subjects_list(*, data: DataOption = Path("data")) -> None:
    """List registered subjects."""
    from study.subjects import subjects

    ids = subjects(data)
    for s in ids:
        typer.echo(s)
    if not ids:  # said on stderr: the list itself (stdout, one ID a line) stays empty for scripts
        typer.echo(_none_registered(data), err=True)


@app.command()
def plan(
    subject: SubjectArgument = None,
    *,
    subject_flag: SubjectFlag = None,
    protocol: ProtocolOption = "paper",
    data: DataOption = Path("data"),
) -> None:
    """Write (or show) the subject's session plan: condition order and seeds."""
    subject = _the_subject(subject, subject_flag, "plan")
    from study.protocol import ProtocolError, load_protocol
    from study.store import StoreError
    from study.subjects import SubjectError, make_plan

    try:
        p = make_plan(data, subject, load_protocol(protocol))
    except (SubjectError, ProtocolError, StoreError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"{p.subject}: protocol {p.protocol}, order {' > '.join(p.order)}")


@app.command()
def status(
    subject: Annotated[
        str | None, typer.Argument(help="One subject (default: all; or --subject).")
    ] = None,
    *,
    subject_flag: SubjectFlag = None,
    data: DataOption = Path("data"),
) -> None:
    """Show where every subject stands."""
    if subject is not None or subject_flag is not None:
        subject = _the_subject(subject, subject_flag, "status")
    from study.store import StoreError
    from study.subjects import SubjectError
    from study.subjects import status as subject_status

    try:
        lines = subject_status(data, subject)
    except (SubjectError, StoreError) as exc:
        raise _fail(str(exc)) from None
    typer.echo("\n".join(lines) if lines else _none_registered(data))


def _none_registered(data: Path) -> str:
    """No subject in ``data``, and whether the folder is there at all (a mistyped folder must
    not read as a study that lost its subjects)."""
    if not data.exists():
        return f"no subjects registered: {data} does not exist (yet)"
    return f"no subjects registered in {data}"


@app.command()
def run(
    subject: SubjectArgument = None,
    *,
    subject_flag: SubjectFlag = None,
    protocol: ProtocolOption = "paper",
    data: DataOption = Path("data"),
    rig: RigOption = "sim-lab",
    live: LiveOption = False,
    live_port: LivePortOption = 8765,
) -> None:
    """Run or resume a subject's session on the rig: a synthetic participant on the simulated lab
    by default, or a person at the participant's screen (--rig sim-person)."""
    subject = _the_subject(subject, subject_flag, "run")
    from devices.screen.station import ScreenError
    from study.log import LogError
    from study.protocol import ProtocolError, load_protocol
    from study.session import run_session
    from study.store import StoreError
    from study.subjects import SubjectError

    try:
        from study.console import TerminalConsole
        from study.rig import RigError, load_rig

        proto = load_protocol(protocol)
        the_rig = load_rig(rig)

        console = TerminalConsole() if TerminalConsole.available() else None
        with _live_view(live, live_port) as view, _terminate_as_interrupt():
            run_session(
                data, subject, proto, on_event=typer.echo, console=console, rig=the_rig, live=view
            )
    except KeyboardInterrupt:
        again = _resume_command(["run", "--subject", subject], protocol, rig, data)
        raise _stopped(f"error: interrupted; '{again}' resumes") from None
    except (ProtocolError, SubjectError, StoreError, LogError, RigError, ScreenError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"{subject}: session complete")


def _resume_command(words: list[str], protocol: str, rig: str, data: Path) -> str:
    """The command that resumes an interrupted one: ``study`` ``words`` and the options it was
    given but the defaults (resumed on another rig, protocol or seed it is refused, so the hint
    must name them)."""
    import shlex

    for name, value, default in (("--protocol", protocol, "paper"), ("--rig", rig, "sim-lab"),
                                 ("--data", str(data), "data")):  # fmt: skip
        words = [*words, name, value] if value != default else words
    return shlex.join(["study", *words])


@app.command()
def check(*, rig: RigOption = "sim-lab") -> None:
    """Open every device of the rig, see it work, stop the robots; exit 1 if anything fails."""
    from study.check import check_rig
    from study.rig import RigError, load_rig

    try:
        the_rig = load_rig(rig)
        findings = check_rig(the_rig)
    except RigError as exc:
        raise _fail(str(exc)) from None
    for f in findings:
        typer.echo(f"{'ok  ' if f.ok else 'FAIL'} {f.device:<7} {f.detail}")
    bad = [f for f in findings if not f.ok]
    if bad:
        raise _fail(f"rig {the_rig.name}: {bad[0].device}: {bad[0].detail}")
    typer.echo(f"rig {the_rig.name}: every device works")


@app.command()
def tlx(
    subject: SubjectArgument = None,
    *,
    subject_flag: SubjectFlag = None,
    condition: Annotated[str, typer.Option(help="NH/NV, H/NV, NH/V or H/V.", callback=_condition)],
    protocol: ProtocolOption = "paper",
    failures: Annotated[int, typer.Option(help="Failed attempts in this condition.", min=0)] = 0,
    ultimate_failure: Annotated[
        bool, typer.Option(help="The condition ended in an ultimate failure.")
    ] = False,
    data: DataOption = Path("data"),
) -> None:
    """Fill the NASA-TLX form for one condition in the terminal (saved once, never overwritten)."""
    subject = _the_subject(subject, subject_flag, "tlx")
    from study.forms import FormAborted, Terminal, performance_index, run_tlx
    from study.protocol import ProtocolError, load_protocol
    from study.store import StoreError, SubjectLock, append_manifest, write_new
    from study.subjects import SubjectError, subject_dir, subjects
    from study.trial import TrialError, parse_condition

    try:
        proto = load_protocol(protocol)
        parse_condition(condition)
        name = condition.strip().upper()
        if subject not in subjects(data):
            raise SubjectError(f"subject: {subject} is not registered")
        path = subject_dir(data, subject) / f"tlx-{name.replace('/', '-')}.json"
        if path.exists():
            raise StoreError(f"{path}: already answered (answers are never overwritten)")
        if failures < 0:
            raise TrialError("failures: must be >= 0")
        lock = SubjectLock(path.parent, "study tlx")
        try:
            with Terminal() as term:
                title = f"subject {subject}, condition {name}"
                answers = run_tlx(term, title, proto.tlx_weights, degraded=proto.degrade_at_line2)
        except BaseException:
            lock.release()
            raise
        record = {
            "subject": subject,
            "condition": name,
            "protocol": proto.name,
            "protocol_sha256": proto.sha256,
            "synthetic": False,
            **answers.as_dict(),
            "failures": failures,
            "ultimate_failure": ultimate_failure,
            "performance_index": performance_index(failures, ultimate_failure),
        }
        with lock:
            write_new(path, record)
            append_manifest(path.parent, path)
    except FormAborted:
        raise _left_form() from None
    except (ProtocolError, SubjectError, StoreError, TrialError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"saved {path} (raw TLX {answers.raw_score():.1f})")


@app.command()
def survey(
    subject: SubjectArgument = None,
    *,
    subject_flag: SubjectFlag = None,
    data: DataOption = Path("data"),
) -> None:
    """Fill the closing survey (satisfaction and helpfulness per condition) in the terminal."""
    subject = _the_subject(subject, subject_flag, "survey")
    from study.forms import FormAborted, Terminal, run_form, survey_items
    from study.store import StoreError, SubjectLock, append_manifest, write_new
    from study.subjects import SubjectError, load_plan, subject_dir, subjects

    try:
        if subject not in subjects(data):
            raise SubjectError(f"subject: {subject} is not registered")
        plan = load_plan(data, subject)
        path = subject_dir(data, subject) / "survey.json"
        if path.exists():
            raise StoreError(f"{path}: already answered (answers are never overwritten)")
        with SubjectLock(path.parent, "study survey"):
            with Terminal() as term:
                values = run_form(
                    term,
                    f"Survey (subject {subject}): smaller is better",
                    survey_items(list(plan.order)),
                )
            answers: dict[str, dict[str, int | str]] = {}
            for key, value in values.items():
                cond, item = key.split("|")
                answers.setdefault(cond, {})[item] = value
            record = {"subject": subject, "synthetic": False, "smaller_is_better": True}
            write_new(path, {**record, "answers": answers})
            append_manifest(path.parent, path)
    except FormAborted:
        raise _left_form() from None
    except (SubjectError, StoreError) as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"saved {path}")


@app.command()
def init(
    folder: Annotated[Path, typer.Argument(help="The new study folder (new or empty).")],
) -> None:
    """Make a study folder: the built-in protocols, course and rigs to edit, data/, reports/."""
    from study.init import InitError, init_study

    try:
        written = init_study(folder)
    except InitError as exc:
        raise _fail(str(exc)) from None
    typer.echo(f"{folder}: a study folder ({len(written)} files, data/, reports/)")
    typer.echo(f"next: cd {folder} && study subjects add A --consent-given --consent-form v1")


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM behaves like Ctrl-C while a trial runs, so the log is finished either way."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _summaries(group: typer.Typer) -> None:
    """Each command's line in its group's help: its docstring's first paragraph as one line
    (typer's rich help keeps the docstring's line breaks there, mid-sentence)."""
    for info in group.registered_commands:
        doc = info.callback.__doc__ if info.callback is not None else None
        if info.short_help is None and doc:
            info.short_help = " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())
    for sub in group.registered_groups:
        if sub.typer_instance is not None:
            _summaries(sub.typer_instance)


def main() -> None:
    """Console-script entry point: usage errors become one line on stderr and exit code 2."""
    global _said_stop
    _said_stop = False
    keep_lost_interrupts()  # Ctrl-C or SIGTERM during numba's compile: one line, not a traceback
    try:
        rc = app(standalone_mode=False)
    except TyperException as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())
            sys.exit(0)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"error: {exc.format_message()}{hint}", err=True)
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        rc = 130
    except OSError as exc:  # a read-only folder, a full disk, ... whatever the command did
        where = f"{exc.filename}: " if exc.filename else ""
        what = exc.strerror or str(exc)
        typer.echo(f"error: {where}{what}; what was recorded before is kept", err=True)
        sys.exit(1)
    if rc == 130 and not _said_stop:
        # typer turns a KeyboardInterrupt the command did not catch into status 130 without a
        # word (and click's Abort, raised for one, carries none): say it, once
        from study.launch import INTERRUPTED

        typer.echo(INTERRUPTED, err=True)
    sys.exit(rc if isinstance(rc, int) else 0)


_summaries(app)  # every command is registered by now, however the app is invoked
