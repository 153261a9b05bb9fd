"""The README and docs/ point at what exists: every relative link, and every file of the project
they name (a benchmark, a test, a protocol, a module), is there. Documents are moved and split;
this keeps their references from going stale."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: fenced blocks and inline code: their brackets and paths are examples, not references
_CODE = re.compile(r"```.*?```|`[^`\n]*`", re.DOTALL)
_LINK = re.compile(r"\]\(([^)\s]+)\)")
#: a project file named in the text (inline code included): a top folder of the layout, then a
#: path ending in one of the project's own file types
_PATH = re.compile(
    r"(?<![\w/.-])((?:benchmarks|tests|protocols|study|devices|controller|docs)/[\w./-]+"
    r"\.(?:py|toml|md|c|h|sh))"
)


def links(text: str) -> list[str]:
    """The relative link targets of a Markdown text, without their anchors."""
    targets = (m.group(1) for m in _LINK.finditer(_CODE.sub("", text)))
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and t.split("#")[0]]


def named_paths(text: str) -> list[str]:
    """The project files a text names; a path with a placeholder (``protocols/NAME.toml``) is
    a pattern, not a file."""
    return [p for p in (m.group(1) for m in _PATH.finditer(text)) if not re.search(r"[A-Z]{2}", p)]


def test_the_scanners_find_what_they_should() -> None:
    text = (
        "See [the log](docs/log-format.md#crc), [web](https://example.org), [here](#top).\n"
        "`[lab.robot](x)` in code is no link. Run benchmarks/fidelity.py or "
        "`tests/study/test_rig.py`; copy protocols/NAME.toml; not mybenchmarks/x.py.\n"
        "```\n[a](inside/a/block.md)\n```\n"
    )
    assert links(text) == ["docs/log-format.md"]
    assert named_paths(text) == ["docs/log-format.md", "benchmarks/fidelity.py",
                                 "tests/study/test_rig.py"]  # fmt: skip


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: p.name)
def test_every_relative_link_resolves(document: Path) -> None:
    missing = [t for t in links(document.read_text()) if not (document.parent / t).exists()]
    assert not missing, f"{document.name} links to missing files: {missing}"


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: p.name)
def test_every_project_file_named_exists(document: Path) -> None:
    missing = [p for p in named_paths(document.read_text()) if not (ROOT / p).exists()]
    assert not missing, f"{document.name} names missing files: {missing}"
