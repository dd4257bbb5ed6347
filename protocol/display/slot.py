"""The loop's latest state in shared memory: a seqlock the loop writes and the display's process reads.

One writer (the control loop's thread) and any number of readers in another process, through a
buffer of `SIZE` bytes (a multiprocessing.shared_memory block, or a bytearray in one process). The
record is a sequence count, then the state: the trial's generation (which `begin_trial` it belongs
to), trial time, wheel angle, target and the tick's stamp (time.perf_counter, which on Linux is
CLOCK_MONOTONIC, one clock for every process of the computer, so the reader may subtract it from
its own perf_counter). The writer makes the count odd, writes the state, makes it even: it never
waits and never fails. A reader takes the count, the state, then the count again, and keeps the
state only when both counts are equal and even (no write overlapped); else it tries again, a few
times, then skips this read. A torn state is never returned.

The order of the stores (count, state, count) is the order of the calls; x86-64 keeps stores and
loads in program order, which is what makes the protocol sound without a fence (a weakly ordered
CPU, e.g. AArch64, gives no such guarantee to Python code).

After the state, two counters the display's process writes (one writer each): connections
refused and page messages not understood.
"""

from __future__ import annotations

import struct
from typing import Any

RECORD = struct.Struct("<Qqdddd")  # count, generation, t [s], theta [rad], target [rad], stamp [s]
COUNT = struct.Struct("<Q")
COUNTERS = struct.Struct("<QQ")  # refused, bad_messages
COUNTERS_AT = RECORD.size
SIZE = RECORD.size + COUNTERS.size
RETRIES = 8  # a read overlapped by this many writes in a row is skipped (a write takes well under 1 us)

State = tuple[int, int, float, float, float, float]  # count, generation, t, theta, target, stamp


class StateSlot:
    """The seqlock over `buffer`: `write` from the one loop thread, `read` from anywhere."""

    __slots__ = ("buffer", "_count")

    def __init__(self, buffer: Any) -> None:
        self.buffer = buffer
        self._count = COUNT.unpack_from(buffer, 0)[0] & ~1  # the writer goes on from a block written before

    def write(self, generation: int, t: float, theta: float, target: float, stamp: float) -> None:
        """Publish a state (two stores: the count made odd with the state, then the count made even)."""
        count = self._count + 1
        RECORD.pack_into(self.buffer, 0, count, generation, t, theta, target, stamp)
        self._count = count + 1
        COUNT.pack_into(self.buffer, 0, count + 1)

    def read(self) -> State | None:
        """The latest whole state (its count first), or None before the first write or when every try overlapped one."""
        buffer = self.buffer
        for _ in range(RETRIES):
            state = RECORD.unpack_from(buffer, 0)
            count = state[0]
            if count & 1 or COUNT.unpack_from(buffer, 0)[0] != count:
                continue  # a write was under way or happened meanwhile: read again
            return state if count else None
        return None


def read_counters(buffer: Any) -> tuple[int, int]:
    """(refused, bad_messages) as the display's process last wrote them."""
    return COUNTERS.unpack_from(buffer, COUNTERS_AT)


def write_counters(buffer: Any, refused: int, bad_messages: int) -> None:
    """The display's process updates its counters (an aligned 8-byte store each)."""
    COUNTERS.pack_into(buffer, COUNTERS_AT, refused, bad_messages)
