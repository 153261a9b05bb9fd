"""Byte work on MCAP records, compiled: :mod:`study.logbulk` places the message records of a
whole log, :mod:`study.logread` walks the records of each chunk."""

from __future__ import annotations

from typing import Any

import numpy as np

from study.kernel.jit import compiled


@compiled
def scatter(buf: Any, at: Any, heads: Any, payload: Any, size: Any) -> None:
    """Message ``i``'s record to ``buf[at[i]:]``: its head (row ``i`` of ``heads``, uint8), then
    its payload, the next ``size[i]`` bytes of ``payload`` (the payloads end to end). The
    records of one channel go to their places among the others' (numpy's fancy indexing would
    need an index per byte)."""
    n, head = heads.shape
    p = 0
    for i in range(n):
        a = at[i]
        for j in range(head):
            buf[a + j] = heads[i, j]
        a += head
        for j in range(size[i]):
            buf[a + j] = payload[p + j]
        p += size[i]


#: What :func:`scan` found wrong at the record it stopped at (0: nothing, the chunk is walked).
SCAN_OK, SCAN_CUT, SCAN_UNKNOWN, SCAN_PAST_END = 0, 1, 2, 3


@compiled
def scan(buf: Any) -> tuple[Any, Any, Any, int, int]:
    """Walk the records of a chunk's bytes ``buf`` (uint8): each record's opcode, the offset of
    its body and its length, and (code, index) of the record where the walk had to stop: cut
    short in its head, of an unknown kind (MCAP version 0 has kinds 0x01-0x0F) or running past
    the end (SCAN_OK and the number of records when none)."""
    n = buf.shape[0]
    cap = n // 9 + 1
    ops = np.empty(cap, dtype=np.uint8)
    body = np.empty(cap, dtype=np.int64)
    size = np.empty(cap, dtype=np.int64)
    pos = 0
    k = 0
    while pos < n:
        if pos + 9 > n:
            return ops, body, size, SCAN_CUT, k
        op = buf[pos]
        length = np.uint64(0)
        for j in range(8):
            length |= np.uint64(buf[pos + 1 + j]) << np.uint64(8 * j)
        ops[k] = op
        body[k] = pos + 9
        if op < 1 or op > 15:
            return ops, body, size, SCAN_UNKNOWN, k
        if length > np.uint64(n - pos - 9):
            return ops, body, size, SCAN_PAST_END, k
        size[k] = np.int64(length)
        pos += 9 + size[k]
        k += 1
    return ops, body, size, SCAN_OK, k


@compiled
def gather(buf: Any, at: Any, width: int) -> Any:
    """``buf[at[i] : at[i] + width]`` for every ``i``, as rows (uint8): a field of every message
    of a channel at once (numpy's fancy indexing would need an index per byte)."""
    n = at.shape[0]
    out = np.empty((n, width), dtype=np.uint8)
    for i in range(n):
        a = at[i]
        for j in range(width):
            out[i, j] = buf[a + j]
    return out
