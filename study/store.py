"""Session data on disk: atomic, never-overwriting writes of JSON records."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import tempfile
from collections.abc import Callable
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


def replace_whole(path: Path, write: Callable[[Path], object], suffix: str = "") -> None:
    """Write ``path`` by ``write(tmp)`` into a temporary file of this call's own beside it (its
    name ends with ``suffix``, for writers that add their own: ``.npz``), then rename that into
    place. A reader sees the old file or the new one, never a part; and two processes writing
    one path at once (a report and a comparison filling one cache) each rename a whole file of
    their own, where one shared temporary name let the second rename find nothing."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # a name of this process and call, which the writer creates itself (so the file gets the
    # umask's mode, as before: mkstemp's would be the owner's alone)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(6)}.tmp{suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read(path: Path) -> Any:
    """Read a JSON record."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise StoreError(f"{path}: not valid JSON ({exc.msg})") from None
    except UnicodeDecodeError as exc:
        raise StoreError(f"{path}: not UTF-8 text (byte {exc.start})") from None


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
    with (folder / MANIFEST).open("a", encoding="utf-8") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())


MANIFEST = "manifest.jsonl"


def manifest_files(folder: Path) -> dict[str, str]:
    """The files ``folder``'s manifest lists, with their SHA-256 (the last entry of each). A
    line cut off by a crash is ignored."""
    out: dict[str, str] = {}
    try:
        text = (folder / MANIFEST).read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return out
    except OSError as exc:
        raise StoreError(f"{folder / MANIFEST}: cannot read ({exc.strerror})") from None
    for line in text.splitlines():
        try:
            entry = json.loads(line)
            out[str(entry["file"])] = str(entry["sha256"])
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return out


def unlisted(folder: Path, known: dict[str, str] | None = None) -> tuple[list[str], list[str]]:
    """Files in ``folder`` (a subject's) that its manifest does not list, and listed files whose
    bytes differ from their recorded SHA-256 (or are gone). The manifest itself, the lock and
    temporary files (names starting with a dot) are not data. ``known``: SHA-256s already
    computed, by name relative to ``folder``."""
    listed = manifest_files(folder)
    known = known or {}

    def digest(name: str) -> str:
        return known.get(name) or sha256_file(folder / name)

    on_disk = sorted(
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if p.is_file() and not p.name.startswith(".") and p.name != MANIFEST
    )
    missing = [f for f in on_disk if f not in listed]
    changed = [
        f
        for f, recorded in sorted(listed.items())
        if not (folder / f).is_file() or digest(f) != recorded
    ]
    return missing, changed


LOCK_NAME = ".session.lock"


def session_holder(folder: Path) -> str | None:
    """Who holds a subject's folder for a session (``SubjectLock``: ``"study run, pid 12 on lab
    since 10:02:03"``), or None when no session runs there. It writes nothing; it holds a shared
    lock for an instant, so a session starting in that instant is refused as if one ran."""
    import fcntl

    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder(folder) or "a session, starting"
    finally:
        os.close(fd)  # a shared lock taken goes with it
    return None


def _holder(folder: Path) -> str:
    """What the session holding ``folder`` says of itself in ``LOCK_NAME`` ("" before it has)."""
    try:
        return (folder / LOCK_NAME).read_text(encoding="utf-8", errors="replace").strip()
    except OSError:
        return ""


class LockedError(StoreError):
    """Another process holds the subject's lock."""


class SubjectLock:
    """An exclusive OS lock on a subject's folder for a whole session (``flock`` on the folder
    itself): the kernel releases it when the holder exits or dies, so a crash never leaves a
    stale lock, and taking it creates nothing. While it holds the lock the holder says who it is
    in ``LOCK_NAME`` (removed when it lets go), for the one who is refused."""

    def __init__(self, folder: Path, what: str) -> None:
        import fcntl
        import socket
        import time

        self.info = folder / LOCK_NAME
        try:
            self._fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as exc:
            raise StoreError(f"{folder}: cannot lock ({exc.strerror})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            holder = _holder(folder) or "starting"
            raise LockedError(
                f"{folder.name}: another session holds this subject ({holder}); "
                "wait for it to end or stop it"
            ) from None
        since = time.strftime("%H:%M:%S")
        text = f"{what}, pid {os.getpid()} on {socket.gethostname()} since {since}\n"
        tmp = self.info.with_name(self.info.name + ".tmp")
        try:
            tmp.write_text(text, encoding="utf-8")
            tmp.replace(self.info)
        except OSError:
            tmp.unlink(missing_ok=True)  # a read-only folder: the lock holds all the same

    def release(self) -> None:
        import fcntl

        if self._fd >= 0:
            with contextlib.suppress(OSError):
                self.info.unlink(missing_ok=True)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> SubjectLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
