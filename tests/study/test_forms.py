"""NASA-TLX in a real pseudo-terminal: arrow keys, review, saving, Ctrl-C."""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path
from typing import Any

import pytest

from study.forms import PAIRS, Terminal, TlxAnswers, performance_index
from study.subjects import add_subject

ROOT = Path(__file__).resolve().parents[2]
UP, DOWN, RIGHT, LEFT, ENTER = "\x1b[A", "\x1b[B", "\x1b[C", "\x1b[D", "\r"


class Pty:
    """``study ...`` running on a pseudo-terminal, driven key by key."""

    def __init__(self, *args: str, window: tuple[int, int] | None = None) -> None:
        self.master, slave = pty.openpty()
        if window is not None:  # columns and rows (a bare pty has none: 0 x 0, size unknown)
            self.window(*window)

        def controlling_terminal() -> None:  # so that Ctrl-C on the terminal sends SIGINT
            os.setsid()
            fcntl.ioctl(0, termios.TIOCSCTTY, 0)

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "study", *args],
            stdin=slave,
            stdout=slave,
            stderr=subprocess.PIPE,
            preexec_fn=controlling_terminal,
        )
        os.close(slave)
        self.screen = ""
        self.pos = 0  # where expect() looks from

    def window(self, columns: int, rows: int) -> None:
        """Give the terminal this size, as a person resizing its window does."""
        fcntl.ioctl(self.master, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))

    def read(self, until: str, timeout: float = 20.0) -> str:
        end = time.monotonic() + timeout
        while until not in self.screen:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"did not see {until!r}; screen: {self.screen[-800:]!r}")
            r, _, _ = select.select([self.master], [], [], left)
            if r:
                try:
                    self.screen += os.read(self.master, 65536).decode(errors="replace")
                except OSError:
                    break
        return self.screen

    def pump(self, timeout: float) -> None:
        """Read what the program writes within ``timeout`` s."""
        r, _, _ = select.select([self.master], [], [], timeout)
        if r:
            with contextlib.suppress(OSError):
                self.screen += os.read(self.master, 65536).decode(errors="replace")

    def expect(self, *options: str, timeout: float = 30.0) -> str:
        """Wait for the first of ``options`` to appear after the previous match; return it."""
        end = time.monotonic() + timeout
        while True:
            found = [(self.screen.find(o, self.pos), o) for o in options]
            hits = [(i, o) for i, o in found if i >= 0]
            if hits:
                i, o = min(hits)
                self.pos = i + len(o)
                return o
            if time.monotonic() >= end:
                raise AssertionError(f"did not see {options}; screen: {self.screen[-800:]!r}")
            self.pump(0.05)

    def keys(self, *seq: str, settle: str | None = None) -> None:
        for k in seq:
            self.screen = ""
            os.write(self.master, k.encode())
            self.read(settle or "Ctrl-C")  # every screen ends with the key help

    def finish(self, timeout: float = 60.0) -> tuple[int, str]:
        """Wait for the program to end, reading the terminal meanwhile: a program whose terminal
        output is not read blocks once the pty's buffer is full, and would never end."""
        end = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < end:
            self.pump(0.1)
        _, err = self.proc.communicate(timeout=max(1.0, end - time.monotonic()))
        os.close(self.master)
        return self.proc.returncode, err.decode()


def short_protocol(tmp: Path, time_limit_s: float = 3.0) -> Path:
    """The paper's protocol cut short: H/V and NH/NV, trials of ``time_limit_s`` whose timeout
    is a measured attempt, the haptic force shown by the pull substitute (a mouse displays no
    force)."""
    text = (ROOT / "protocols" / "paper.toml").read_text()
    text = text.replace(
        '"courses/s-corridor.toml"', json.dumps(str(ROOT / "protocols/courses/s-corridor.toml"))
    )
    text = text.replace("time_limit_s = 100.0", f"time_limit_s = {time_limit_s}")
    text = text.replace('failure = ["collision", "timeout"]', 'failure = ["collision"]')
    text = text.replace("demographics = true", "demographics = false")
    text = text.replace("default_gain = 52.0", 'default_gain = 52.0\nsubstitute = "pull"')
    text = text.replace('name = "paper"', 'name = "short"')
    head, _, _ = text.partition("[[conditions]]")
    head += '[[conditions]]\nname = "H/V"\nhaptic = true\nvisual = true\n\n'
    head += '[[conditions]]\nname = "NH/NV"\nhaptic = false\nvisual = false\n'
    path = tmp / "short.toml"
    path.write_text(head)
    return path


@pytest.fixture
def data(tmp_path: Path) -> Path:
    d = tmp_path / "data"
    add_subject(d, "A", consent_given=True, form_version="v1")
    return d


def _planned(d: Path, seed: int = 5) -> None:
    """Plan subject A from a fixed seed, so that a session's trials are reproducible."""
    from study.protocol import load_protocol
    from study.subjects import make_plan

    make_plan(d, "A", load_protocol("paper"), seed=seed)


def _answer_until(t: Pty, stop: str) -> None:
    """As the experimenter, until ``stop`` appears: Enter for the offered haptic gains, and ``e``
    to end each condition's practice as soon as its first run is live (the live line, on this
    80-column terminal in its narrow layout: every figure and the shortened keys)."""
    live = "||d|| "  # then the figure, "mm  e:end a:abort"
    while True:
        what = t.expect("gain to try", "e:end a:abort", "gain the participant chose", stop,
                        timeout=120)  # fmt: skip
        if what == stop:
            return
        if what == "e:end a:abort":
            assert live in t.screen[t.screen.rfind("\r") :]
            os.write(t.master, b"e")
            t.expect("practice over")  # past the status lines still on the way
        else:
            os.write(t.master, b"\r")


def _through_practice(t: Pty) -> None:
    """Through the first condition's practice, until its first measured attempt starts."""
    _answer_until(t, "attempt 1")


def _rate(t: Pty, steps: list[int]) -> None:
    """Set each item: the first Right sets 50, then each Right/Left moves 5."""
    for i, n in enumerate(steps):
        t.keys(RIGHT)
        for _ in range(abs(n)):
            t.keys(RIGHT if n > 0 else LEFT)
        if i < len(steps) - 1:
            t.keys(DOWN)


def _save(t: Pty, path: Path) -> dict[str, Any]:
    """From the last item: to Review, Enter, "y"; the command ends well; the saved answers."""
    t.keys(DOWN)
    t.keys(ENTER, settle="Save these answers?")
    os.write(t.master, b"y")
    code, err = t.finish()
    assert code == 0, err
    saved: dict[str, Any] = json.loads(path.read_text())
    return saved


def test_fill_review_and_save(data: Path) -> None:
    t = Pty("tlx", "A", "--condition", "h/v", "--failures", "2", "--data", str(data))
    t.read("NASA-TLX")
    t.read("Mental Demand")
    t.keys(DOWN, DOWN, DOWN, DOWN, DOWN, DOWN, ENTER)  # straight to Review: refused, items unset
    assert "Please answer every item first" in t.screen
    for _ in range(6):
        t.keys(UP)
    _rate(t, [4, -10, 0, 10, -3, 2])  # 70, 0, 50, 100, 35, 60
    t.keys(DOWN)
    t.keys(ENTER, settle="Save these answers?")
    assert "raw score 52.5" in t.screen
    t.keys("n", settle="Review and save")  # back to change one
    t.keys(UP, LEFT)  # frustration 60 -> 55
    saved = _save(t, data / "A" / "tlx-H-V.json")
    assert saved["ratings"] == {
        "mental": 70,
        "physical": 0,
        "temporal": 50,
        "performance": 100,
        "effort": 35,
        "frustration": 55,
    }
    assert saved["raw_score"] == pytest.approx(310 / 6)
    assert saved["performance_index"] == 40  # 20 x 2 failures, beside the own rating (100)
    assert saved["weights"] is None
    assert saved["synthetic"] is False


def test_a_window_too_small_for_the_form_asks_to_be_made_larger(data: Path) -> None:
    """In a window narrower or lower than the form, its lines would wrap and push its top out of
    sight: it asks for a larger window instead (in lines that fit), and draws itself as soon as
    the window is larger, no key pressed; the answers then save as ever."""
    t = Pty("tlx", "A", "--condition", "NH/NV", "--data", str(data), window=(40, 14))
    t.read("Ctrl-C leaves the form.")
    screen = t.screen.rsplit("\x1b[2J\x1b[H", 1)[-1]
    assert "Mental Demand" not in screen
    assert "Please make this window larger" in screen
    assert "the window has 40 x 14" in screen.replace("\r\n", " ")
    assert max(len(line) for line in screen.split("\r\n")) <= 40
    t.screen = ""
    t.window(100, 30)
    t.read("Mental Demand")
    assert "make this window larger" not in t.screen
    _rate(t, [0, 1, 2, 3, 4, 5])  # 50, 55, ... 75
    saved = _save(t, data / "A" / "tlx-NH-NV.json")
    assert saved["ratings"] == {"mental": 50, "physical": 55, "temporal": 60,
                                "performance": 65, "effort": 70, "frustration": 75}  # fmt: skip


def test_ctrl_c_saves_nothing(data: Path) -> None:
    before = {p.name: p.read_bytes() for p in (data / "A").iterdir()}
    t = Pty("tlx", "A", "--condition", "NH/NV", "--data", str(data))
    t.read("Mental Demand")
    t.keys(RIGHT, RIGHT, DOWN, RIGHT)
    os.write(t.master, b"\x03")
    code, err = t.finish()
    assert code == 130
    assert "nothing was saved" in err
    after = {p.name: p.read_bytes() for p in (data / "A").iterdir() if p.name != ".session.lock"}
    assert after == before  # byte for byte (the form held the subject's lock, now free)


def test_answers_are_never_overwritten(data: Path) -> None:
    (data / "A" / "tlx-NH-V.json").write_text("{}")
    r = subprocess.run(
        [sys.executable, "-m", "study", "tlx", "A", "--condition", "NH/V", "--data", str(data)],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 1
    assert "already answered" in r.stderr
    assert (data / "A" / "tlx-NH-V.json").read_text() == "{}"


def test_weighted_score_and_performance_index() -> None:
    ratings = {
        "mental": 80,
        "physical": 10,
        "temporal": 50,
        "performance": 30,
        "effort": 60,
        "frustration": 40,
    }
    # Hand-computed: mental wins all 5 of its pairs, physical none, and so on.
    rank = ["mental", "effort", "temporal", "frustration", "performance", "physical"]
    pairs = {f"{a}/{b}": (a if rank.index(a) < rank.index(b) else b) for a, b in PAIRS}
    answers = TlxAnswers(ratings, pairs)
    assert answers.weights() == {
        "mental": 5,
        "effort": 4,
        "temporal": 3,
        "frustration": 2,
        "performance": 1,
        "physical": 0,
    }
    assert answers.weighted_score() == pytest.approx(
        (80 * 5 + 60 * 4 + 50 * 3 + 40 * 2 + 30 * 1) / 15
    )
    assert answers.raw_score() == pytest.approx(270 / 6)
    assert [performance_index(n, False) for n in range(6)] == [0, 20, 40, 60, 80, 100]
    assert performance_index(5, True) == 100


def test_demographics_form_at_registration(tmp_path: Path) -> None:
    data = tmp_path / "data"
    t = Pty("subjects", "add", "B", "--consent-given", "--consent-form", "v1", "--data", str(data))
    t.read("About you")
    t.keys(RIGHT, RIGHT)  # age: first option, then the next: 20-29
    t.keys(DOWN, RIGHT)  # handedness: right
    t.keys(
        DOWN, RIGHT, RIGHT, RIGHT, RIGHT, RIGHT, RIGHT, RIGHT
    )  # games: never, then 6 on past its 5 choices: wraps to sometimes
    t.keys(DOWN, LEFT, LEFT)  # teleoperation: Left from unset picks the first, then back round
    t.keys(DOWN)
    t.keys(ENTER, settle="Save these answers?")
    os.write(t.master, b"y")
    code, err = t.finish()
    assert code == 0, err
    rec = json.loads((data / "B" / "subject.json").read_text())
    assert rec["demographics"] == {
        "age_band": "20-29",
        "handedness": "right",
        "games": "sometimes",
        "teleoperation": "prefer not to say",  # every question can be declined: its last choice
    }
    assert rec["consent"]["form_version"] == "v1"


def test_leaving_the_demographics_form_registers_nothing(tmp_path: Path) -> None:
    data = tmp_path / "data"
    t = Pty("subjects", "add", "B", "--consent-given", "--consent-form", "v1", "--data", str(data))
    t.read("About you")
    t.keys(RIGHT)
    os.write(t.master, b"\x03")
    code, _ = t.finish()
    assert code == 130
    assert not (data / "B").exists()


def test_survey_in_the_terminal(data: Path) -> None:
    from study.protocol import load_protocol
    from study.subjects import make_plan

    plan = make_plan(data, "A", load_protocol("paper"), seed=3)
    t = Pty("survey", "A", "--data", str(data))
    t.read("Survey")
    for i in range(8):  # 4 conditions x (satisfaction, helpfulness): each set to 50, then i left
        t.keys(RIGHT)
        for _ in range(i):
            t.keys(LEFT)
        t.keys(DOWN)
    t.keys(ENTER, settle="Save these answers?")
    os.write(t.master, b"y")
    code, err = t.finish()
    assert code == 0, err
    saved = json.loads((data / "A" / "survey.json").read_text())
    first = plan.order[0]
    assert saved["answers"][first] == {"satisfaction": 50, "helpfulness": 45}
    assert saved["answers"][plan.order[3]] == {"satisfaction": 20, "helpfulness": 15}


def test_ctrl_c_in_the_middle_of_a_trial_then_resume(data: Path) -> None:
    from study.logread import read_log
    from study.protocol import load_protocol
    from study.session import run_session

    _planned(data)
    t = Pty("run", "--subject", "A", "--data", str(data))
    _through_practice(t)  # the first measured attempt is starting
    t.expect("||d|| ")  # its live status line is up: the trial runs (not between two steps)
    os.write(t.master, b"\x03")  # Ctrl-C on the terminal: SIGINT
    code, err = t.finish()
    assert code == 130, err
    assert "resumes" in err
    [first] = list(data.glob("A/*/attempt-01.json"))
    rec = json.loads(first.read_text())
    assert rec["outcome"] == "aborted"
    assert read_log(first.with_suffix(".mcap")).complete
    run_session(data, "A", load_protocol("paper"))  # resume
    # The attempt was run again (its outcome is the synthetic driver's: usually a success).
    assert json.loads(first.with_name("attempt-02.json").read_text())["outcome"] in (
        "success",
        "collision",
        "timeout",
    )
    assert len(list(data.glob("A/tlx-*.json"))) == 4


def test_console_keys_abort_an_attempt_in_a_real_terminal(data: Path, tmp_path: Path) -> None:
    # Two conditions of 20 s trials: the key is what is tested, not a whole session's driving.
    protocol = short_protocol(tmp_path, time_limit_s=20.0)
    t = Pty("run", "--subject", "A", "--data", str(data), "--protocol", str(protocol))
    _through_practice(t)
    t.expect("||d|| ")  # the live status line is up
    os.write(t.master, b"a")
    _answer_until(t, "session complete")  # the other conditions' practice
    code, err = t.finish()
    assert code == 0, err
    from study.subjects import load_plan

    first = data / "A" / load_plan(data, "A").order[0].replace("/", "-") / "attempt-01.json"
    rec = json.loads(first.read_text())
    assert (rec["outcome"], rec["reason"]) == ("aborted", "aborted by the experimenter")
    # The attempt was run again (its outcome is the synthetic driver's: usually a success).
    assert json.loads(first.with_name("attempt-02.json").read_text())["outcome"] in (
        "success",
        "collision",
        "timeout",
    )


def test_a_lone_esc_does_not_swallow_the_next_key() -> None:
    """On a real pseudo-terminal: Esc alone, then keys; arrows and application-mode arrows whole;
    Esc followed at once by a letter (Alt+letter) gives Esc and keeps the letter."""
    master, slave = pty.openpty()
    try:
        with Terminal(fd_in=slave, out=io.StringIO()) as term:
            os.write(master, b"\x1b")
            assert term.key() == "esc"
            os.write(master, b"5")
            assert term.key() == "5"  # was swallowed as the tail of an escape sequence
            os.write(master, b"\x1b")
            assert term.key() == "esc"
            os.write(master, b"\x1b[A")  # an arrow after a lone Esc
            assert term.key() == "up"
            os.write(master, b"\x1bOB\x1b[C\x1bx\r")
            assert [term.key() for _ in range(5)] == ["down", "right", "esc", "x", "enter"]
            os.write(master, b"\x1b[1;5A")  # Ctrl+Up: read whole, not left half-read
            assert term.key() == "\x1b[1;5A"
            os.write(master, b"y")
            assert term.key() == "y"
    finally:
        os.close(master)
        os.close(slave)


def test_the_tlx_asks_about_the_degraded_part_only_where_the_protocol_degrades() -> None:
    """The form said "after the red line (degraded tracking)" in a protocol without degradation."""
    from study.forms import CTRL_C, FormAborted, run_tlx

    class Screen:
        def __init__(self) -> None:
            self.shown: list[list[str]] = []

        def show(self, lines: list[str]) -> None:
            self.shown.append(lines)

    for degraded, said in ((True, "after the red line (degraded tracking)"),
                           (False, "Rate the trial as a whole.")):  # fmt: skip
        screen = Screen()
        with pytest.raises(FormAborted):
            run_tlx(screen, "subject A, condition H/V", False, lambda: CTRL_C, degraded=degraded)  # type: ignore[arg-type]
        (first,) = screen.shown
        assert first[0] == "NASA-TLX: subject A, condition H/V"
        assert said in first[1]
