"""``study init DIR``: a study folder of its own, with the built-in files to edit.

The folder holds copies of the built-in protocols, courses, rigs and populations in
``protocols/`` (the same layout as the repository's), ``data/`` for the sessions, ``reports/``
for the report and a short README. Run from inside it, every command finds these copies first: a
name such as ``paper`` or ``sim-lab`` is looked up in ``./protocols`` before the built-in files
(:func:`study.protocol.find_file`), and ``--data``/``--reports`` default to ``data``/``reports``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from study.protocol import PROTOCOLS

README = """\
# {name}

A study folder made by `study init` (teleop-study {version}). Run every command from here.

- `protocols/`: this study's protocols (`paper.toml`, `performance.toml`), its course
  (`courses/`), its rigs (`rigs/`) and its synthetic participants' pool (`populations/`), copied
  from the built-in files: edit them here. A name such as `--protocol paper` or `--rig sim-lab`
  means the file in this folder; a path works too.
- `data/`: the sessions (`study run`, `study demo`), one folder per participant, by
  pseudonymous ID only. Keep it backed up; nothing in it is ever overwritten.
- `reports/`: what `study report` writes (`report.md` with its figures, tables, CSV).

Start with:

```sh
study subjects add A --consent-given --consent-form v1
study plan A
study run --subject A            # a synthetic participant on the simulated lab
study report
```

or `study demo` for a whole synthetic study. `study --help` lists every command.

A person at the participant's screen drives the simulated lab with a mouse (`--rig sim-person`),
which cannot push back, so the H conditions need the haptic force shown another way:
`protocols/pilot.toml` is `paper.toml` with, under `[haptic]`, `substitute = "pull"` (the command
is pulled toward the feasible line); edit a copy under another name to change it (a subject's
protocol never changes once it is planned), then

```sh
study subjects add P1 --consent-given --consent-form v1
study run --subject P1 --rig sim-person --protocol pilot
```
"""


class InitError(ValueError):
    """The folder cannot be made a study folder; the message says why."""


def init_study(folder: Path) -> list[Path]:
    """Make ``folder`` a study folder; return the files written. Refuses a non-empty folder."""
    from study import __version__

    if folder.exists() and not folder.is_dir():
        raise InitError(f"{folder}: is a file, not a folder")
    if folder.is_dir() and any(folder.iterdir()):
        raise InitError(f"{folder}: not empty (a study folder is made in a new or empty folder)")
    written: list[Path] = []
    for source in sorted(PROTOCOLS.rglob("*.toml")):
        target = folder / "protocols" / source.relative_to(PROTOCOLS)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
        written.append(target)
    for sub in ("data", "reports"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    readme = folder / "README.md"
    readme.write_text(README.format(name=folder.resolve().name, version=__version__))
    written.append(readme)
    return written
