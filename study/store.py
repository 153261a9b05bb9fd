"""Session data on disk: atomic, never-overwriting writes of JSON records."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


class StoreError(OSError):
    """A record that cannot be written or read."""


def write_new(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temp file, fsync, link) and only if
    ``path`` does not exist yet: a record, once written, is never replaced."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)  # fails if the record exists: nothing is ever overwritten
        except FileExistsError:
            raise StoreError(f"{path}: already exists (records are never overwritten)") from None
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    finally:
        Path(tmp).unlink(missing_ok=True)


def read(path: Path) -> Any:
    """Read a JSON record."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise StoreError(f"{path}: not valid JSON ({exc.msg})") from None


def sha256_file(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    import hashlib

    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def append_manifest(folder: Path, path: Path) -> None:
    """Add a file and its SHA-256 to ``folder/manifest.jsonl`` (append-only, fsynced)."""
    import time

    line = json.dumps(
        {
            "file": str(path.relative_to(folder)),
            "sha256": sha256_file(path),
            "recorded": time.time(),
        },
        sort_keys=True,
    )
    with (folder / "manifest.jsonl").open("a", encoding="utf-8") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())
