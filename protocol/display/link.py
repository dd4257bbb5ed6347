"""The session's end of the display's process boundary: messages out, reports in, never a wait in the loop.

Low-rate traffic only (the loop's state goes through the shared-memory slot): the session's scene
changes, trial begins and ends and phase events go out through a queue that a sender thread
writes to the pipe (a put never blocks, whichever thread makes it, the loop's included); the
display's reports (page answers, "I'm ready" presses, page counts, a trial's frames) come back
on a second pipe, read by a receiver thread that hands them to the hub. A pipe that ends (the
display's process died) marks the link lost; the session goes on without its display.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

Report = Callable[[tuple], None]


class Link:
    """Two pipes and their threads: `send` (any thread, never blocks), reports to `on_report`, `request` and wait."""

    def __init__(self, out: Connection, back: Connection, on_report: Report, on_lost: Callable[[str], None]) -> None:
        self._out, self._back = out, back
        self._on_report, self._on_lost = on_report, on_lost
        self._queue: queue.SimpleQueue[tuple | None] = queue.SimpleQueue()
        self._replies: queue.SimpleQueue[tuple] = queue.SimpleQueue()
        self.lost: str | None = None  # why the display's process is gone (None while it answers)
        self.closing = False  # set by the server's stop(): the pipes' end is then no loss
        self._sender = threading.Thread(target=self._send_all, name="display-link-out", daemon=True)
        self._receiver = threading.Thread(target=self._receive_all, name="display-link-in", daemon=True)

    def start(self) -> Link:
        self._sender.start()
        self._receiver.start()
        return self

    def send(self, message: tuple) -> None:
        """Queue a message for the display's process (one put: never waits, also from the loop's thread)."""
        self._queue.put(message)

    def request(self, message: tuple, kind: str, key: Any, timeout: float) -> tuple | None:
        """Send and wait for the reply of `kind` about `key` (None when the display is lost or does not answer)."""
        if self.lost is not None:
            return None
        self.send(message)
        try:
            while True:
                reply = self._replies.get(timeout=timeout)
                if reply[0] == "lost":
                    return None
                if reply[0] == kind and reply[1] == key:
                    return reply
        except queue.Empty:
            return None

    def close(self, timeout: float = 2.0) -> None:
        """Stop both threads (after the display's process has ended) and close the pipes."""
        self.closing = True
        self._queue.put(None)
        for thread in (self._sender, self._receiver):
            if thread.is_alive():
                thread.join(timeout)
        for conn in (self._out, self._back):
            conn.close()

    def _send_all(self) -> None:
        while True:
            message = self._queue.get()
            if message is None:
                return
            if self.lost is not None:
                continue  # nobody reads: dropped
            try:
                self._out.send(message)
            except (OSError, ValueError):  # the display's process is gone (a broken pipe)
                self._lose("its pipe broke")

    def _receive_all(self) -> None:
        while True:
            try:
                report = self._back.recv()
            except (EOFError, OSError):
                if not self.closing:
                    self._lose("its process ended")
                self._replies.put(("lost",))
                return
            if report[0] == "frames":
                self._replies.put(report)
                continue
            try:
                self._on_report(report)
            except Exception:  # noqa: BLE001 - one report the session could not take must not end the reports
                pass

    def _lose(self, why: str) -> None:
        if self.lost is None and not self.closing:
            self.lost = f"the participant's display stopped ({why}); the session goes on without it"
            try:
                self._on_lost(self.lost)
            except Exception:  # noqa: BLE001 - e.g. the session's journal has just closed: nothing more to tell
                pass
