"""``study.store.replace_whole``: a file rewritten in place is never seen in part, and writers
of one path at once (a report and a comparison filling one cache of log summaries) do not
trip over each other's temporary file."""

from __future__ import annotations

import functools
import multiprocessing
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from study.store import replace_whole


def _write_many(path: str, tag: int, n: int, start: multiprocessing.synchronize.Barrier) -> None:
    start.wait()
    for i in range(n):
        arrays = {"tag": np.array(tag), "data": np.full(20_000, float(i))}
        replace_whole(Path(path), functools.partial(_savez, arrays), suffix=".npz")


def _savez(arrays: dict[str, Any], path: Path) -> None:
    np.savez(path, **arrays)


def test_two_processes_writing_one_cache_file_both_finish_and_leave_a_whole_file(
    tmp_path: Path,
) -> None:
    path = tmp_path / "cache" / "summary.npz"
    ctx = multiprocessing.get_context("spawn")
    start = ctx.Barrier(2)
    procs = [ctx.Process(target=_write_many, args=(str(path), t, 40, start)) for t in (1, 2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0]  # a shared temporary name failed one of them
    with np.load(path) as z:  # one writer's last whole file
        assert int(z["tag"]) in (1, 2)
        assert z["data"].shape == (20_000,)
        assert (z["data"] == 39.0).all()
    assert [p.name for p in path.parent.iterdir()] == ["summary.npz"]  # no temporary file left


def test_a_write_that_fails_keeps_the_old_file_and_leaves_no_temporary_file(
    tmp_path: Path,
) -> None:
    path = tmp_path / "report.md"
    replace_whole(path, lambda tmp: tmp.write_text("old\n"))

    def half(tmp: Path) -> None:
        tmp.write_text("new, in pa")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        replace_whole(path, half)
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
    # a writer that names its own file (numpy adds .npz unless the name ends with it)
    replace_whole(tmp_path / "a.npz", lambda tmp: np.savez(tmp, x=np.arange(3)), suffix=".npz")
    with np.load(tmp_path / "a.npz") as z:
        assert z["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "report.md"]
    # the file has the mode the umask gives a new file, as a plain write would
    mask = os.umask(0o022)
    try:
        replace_whole(tmp_path / "shared.md", lambda tmp: tmp.write_text("for the lab\n"))
        assert (tmp_path / "shared.md").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(mask)
