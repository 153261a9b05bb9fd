"""Screenshots of the participant's screen for the docs (docs/img/screen-*.png).

Run: ``.venv/bin/python benchmarks/screenshots.py`` under a display (``xvfb-run -a`` will do;
without one it draws with SDL's dummy driver).
Drives 6 s of the simulated lab through the window with a scripted mouse path in NH/NV and H/V
and saves the picture the window last drew.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

from devices.screen.station import ParticipantScreen
from study.lab import person_seat, screen_scene, simulated_lab
from study.trial import TrialSetup, run_trial

PATH = [
    {"t": 0.1, "type": "mousedown", "pos": [800, 196]},
    {"t": 3.0, "type": "motion", "pos": [760, 190]},
]


def main() -> None:
    if "DISPLAY" not in os.environ:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    out = _here.parent / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    for condition in ("NH/NV", "H/V"):
        setup = TrialSetup(condition=condition, seed=1, time_limit=6.0)
        screen = ParticipantScreen(
            screen_scene(setup.course), input="mouse", substitute="pull", script=[PATH]
        )
        screen.open()
        try:
            lab = simulated_lab(setup, person_seat(screen, "pull"), wall_clock=True)
            screen.begin()
            run_trial(setup, lab=lab)
            path = out / f"screen-{condition.replace('/', '-')}.png"
            screen.screenshot(str(path))
            print(path)
        finally:
            screen.close()


if __name__ == "__main__":
    main()
