"""The project as a user installs it: a wheel (not the editable checkout), run from elsewhere.

The wheel is built from this checkout (``pip wheel``) and installed into a fresh venv without
its dependencies; the venv borrows the test venv's site-packages for those through a plain path
line (a ``.pth`` line adds a folder but runs none of its ``.pth`` files, so the checkout's
editable hook stays out). Every command then runs from a folder outside the repository, and the
code it runs is checked to be the wheel's.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv holding the wheel; returns its ``bin`` folder."""
    base = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(base), str(ROOT)],
        check=True,
        timeout=300,
    )
    (wheel,) = base.glob("teleop_study-*.whl")
    env = base / "venv"
    venv.create(env, with_pip=False)
    purelib = Path(sysconfig.get_path("purelib", vars={"base": str(env), "platbase": str(env)}))
    (purelib / "borrowed-dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(env / "bin" / "python"), "install", "-q",
         "--no-deps", "--no-build-isolation", str(wheel)],
        check=True,
        timeout=300,
    )  # fmt: skip
    return env / "bin"


def _study(bin_: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    environ = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        [str(bin_ / "study"), *args],
        cwd=cwd,
        env=environ,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_the_wheel_ships_the_built_in_files(installed: Path) -> None:
    (wheel,) = installed.parent.parent.glob("teleop_study-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ROOT.glob("protocols/**/*.toml"):
        assert name.relative_to(ROOT).as_posix() in names, name
    assert "devices/firmware/robot.c" in names
    assert "study/schemas/foxglove.SceneUpdate.json" in names  # Foxglove's schemas, for the logs
    assert not any(n.startswith(("tests/", "benchmarks/", "data/", "reports/")) for n in names)
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(wheel).read(meta).decode()
    assert "License-Expression: MIT" in text
    assert "Requires-Python: >=3.11" in text
    requires = [line for line in text.splitlines() if line.startswith("Requires-Dist:")]
    runtime = [line for line in requires if "extra ==" not in line]
    # the GPL ANOVA package and the two large single-purpose ones are not runtime dependencies
    for heavy in ("pingouin", "pyarrow", "imageio-ffmpeg"):
        assert not any(heavy in line for line in runtime), heavy
    assert any("pyarrow" in line and 'extra == "parquet"' in line for line in requires)
    assert any("imageio-ffmpeg" in line and 'extra == "video"' in line for line in requires)


def test_the_installed_wheel_runs_from_an_empty_folder(installed: Path, tmp_path: Path) -> None:
    where = subprocess.run(
        [str(installed / "python"), "-c",
         "import study, protocols, controller, devices; "
         "print(study.__file__); print(protocols.__file__)"],
        cwd=tmp_path, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    venv_root = installed.parent
    assert all(Path(w).is_relative_to(venv_root) for w in where), where  # not the checkout
    r = _study(installed, tmp_path, "sim", "--seed", "1", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["condition"]
    r = _study(installed, tmp_path, "check", "--rig", "sim-lab")
    assert r.returncode == 0, r.stderr
    for subject, protocol in (("A", "paper"), ("B", "performance")):
        r = _study(installed, tmp_path, "subjects", "add", subject, "--consent-given",
                   "--consent-form", "v1", "--no-demographics")  # fmt: skip
        assert r.returncode == 0, r.stderr
        r = _study(installed, tmp_path, "plan", subject, "--protocol", protocol)
        assert r.returncode == 0, r.stderr
        plan = json.loads((tmp_path / "data" / subject / "plan.json").read_text())
        assert plan["protocol"] == protocol
    r = _study(installed, tmp_path, "plan", "A", "--protocol", "nope")
    assert r.returncode == 1
    assert "nope: no such file, nor a built-in protocol (paper, performance, pilot)" in r.stderr


def test_a_study_folder_from_init_is_found_from_inside(installed: Path, tmp_path: Path) -> None:
    r = _study(installed, tmp_path, "init", "lab")
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "lab"
    for name in ("paper.toml", "performance.toml", "courses/s-corridor.toml", "rigs/sim-lab.toml",
                 "populations/default.toml"):  # fmt: skip
        assert (folder / "protocols" / name).is_file(), name
    assert (folder / "data").is_dir()
    assert (folder / "reports").is_dir()
    assert "study run" in (folder / "README.md").read_text()
    # edit the study's own copy: the commands run inside the folder use it
    paper = folder / "protocols" / "paper.toml"
    paper.write_text(paper.read_text().replace('name = "paper"', 'name = "our-lab"', 1))
    assert _study(installed, folder, "subjects", "add", "P1", "--consent-given",
                  "--consent-form", "v1", "--no-demographics").returncode == 0  # fmt: skip
    r = _study(installed, folder, "plan", "P1")
    assert r.returncode == 0, r.stderr
    plan = json.loads((folder / "data" / "P1" / "plan.json").read_text())
    assert plan["protocol"] == "our-lab"
    again = _study(installed, tmp_path, "init", "lab")
    assert again.returncode == 1
    assert again.stderr.startswith("error: lab: not empty")


def _runtime_requirements() -> dict[str, str]:
    """Every distribution the installed project needs at run time (no extras), transitively,
    with its licence as its metadata states it."""
    from importlib import metadata

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    seen: dict[str, str] = {}
    todo = ["teleop-study"]
    while todo:
        name = todo.pop()
        dist = metadata.distribution(name)
        meta: dict[str, Any] = dist.metadata.json
        classifiers = [c for c in meta.get("classifier", []) if c.startswith("License ::")]
        short = meta.get("license", "")  # some packages put the whole licence text here
        seen[canonicalize_name(name)] = " ".join(
            [meta.get("license_expression", ""), short if len(short) < 80 else "", *classifiers]
        )
        for line in dist.requires or []:
            req = Requirement(line)
            if req.marker is not None and not req.marker.evaluate({"extra": ""}):
                continue
            key = canonicalize_name(req.name)
            if key not in seen and key not in todo:
                todo.append(key)
    del seen["teleop-study"]
    return seen


def test_every_runtime_dependency_is_listed_with_a_licence_that_is_not_gpl() -> None:
    from packaging.utils import canonicalize_name

    doc = (ROOT / "docs" / "dependencies.md").read_text()
    listed = {canonicalize_name(w) for w in re.findall(r"[A-Za-z][\w.-]*[\w]", doc)}
    requirements = _runtime_requirements()
    assert {"numpy", "scipy", "statsmodels", "mcap", "typer"} <= set(requirements)
    for name, licence in requirements.items():
        assert name in listed, f"{name} is a runtime dependency missing from docs/dependencies.md"
        gpl = re.search(r"\bA?GPL\b|General Public License", licence)
        lesser = re.search(r"LGPL|Lesser", licence)
        assert not gpl or lesser, f"{name} is GPL: {licence}"
