"""The participant display's page and its WebSocket, served in the display's own process.

Built on `websockets` (asyncio), in a process started by protocol.display.server (the
multiprocessing "spawn" context), so that its work (JSON, asyncio, WebSocket framing at the
display's rate per page, the page's frame reports) never takes the control loop's interpreter
lock. The page is served only with the session's secret key in its URL, and the WebSocket accepts
a connection only with the key and with an Origin that is the page's own (the Host it was served
from), so a display opened to the lab network for a tablet lets no one else watch or answer. Each
connection gets the scene when it changes and the latest tick state (read from the shared-memory
slot) at the display's rate; a slow, closed, reloaded or second page only changes what that page
receives. The process ends when the session says stop, or by itself when the session's process is
gone (its pipe ends, or this process's parent changes).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import os
import time
from importlib import resources
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from protocol.display.affinity import place_this_process
from protocol.display.mirror import Mirror
from protocol.display.slot import StateSlot, write_counters

LOOPBACK = ("127.0.0.1", "localhost", "::1")
ASSETS = {"/display.js": "application/javascript", "/display.css": "text/css"}
PAGE = "index.html"
PULL_GAP = 0.75  # a page's frame may ask for a state this fraction of 1/rate_hz after the last one
LEAD_S = 0.006  # a state leaves this long before the page's next frame is due (the way there, a margin)
MAX_MESSAGE = 16 * 1024  # a page's message (a frame report, an answer) is small
PARENT_CHECK_S = 0.5  # how often the process checks that the session's process is still its parent
FLUSH_S = 1.0  # at stop, how long the pages are given to receive the last scene (a replay's "finished")
HEADERS = [("Cache-Control", "no-store"), ("Referrer-Policy", "no-referrer"), ("X-Content-Type-Options", "nosniff"),
           ("Content-Security-Policy", "default-src 'self'; connect-src 'self'; style-src 'self'; script-src 'self'")]


def _asset(name: str) -> bytes:
    return resources.files("protocol.display").joinpath("page", name).read_bytes()


def _response(status: int, reason: str, body: bytes, content_type: str) -> Response:
    headers = Headers([("Content-Type", content_type), ("Content-Length", str(len(body))), *HEADERS])
    return Response(status, reason, headers, body)


def _refuse(status: int, reason: str, sentence: str) -> Response:
    return _response(status, reason, sentence.encode() + b"\n", "text/plain; charset=utf-8")


def run_display_process(commands: Connection, reports: Connection, block: str, secret: str,
                        settings: dict[str, Any], host: str, port: int, cpus: list[int] | None, parent: int) -> None:
    """The display process's whole life (the target of protocol.display.server's Process)."""
    place_this_process(cpus)
    shm = SharedMemory(name=block)
    try:
        pages = PageServer(Mirror(StateSlot(shm.buf)), reports, shm.buf, secret, settings, host, port)
        try:
            asyncio.run(pages.main(commands, parent))
        except Exception as exc:  # noqa: BLE001 - told to the session (start() makes it one sentence)
            _tell(reports, ("error", str(exc) or type(exc).__name__))
        del pages
    finally:
        shm.close()


def _tell(reports: Connection, message: tuple) -> bool:
    """Send a report to the session's process; False when it is gone."""
    try:
        reports.send(message)
        return True
    except (OSError, ValueError):
        return False


class PageServer:
    """Serves the mirror's scene and state to pages on host:port (port 0: any free port) until told to stop."""

    def __init__(self, mirror: Mirror, reports: Connection, counters: Any, secret: str, settings: dict[str, Any],
                 host: str, port: int) -> None:
        self.mirror = mirror
        self.host = host
        self.port = int(port)
        self.secret = secret
        self.settings = settings
        self.rate_hz = float(settings["rate_hz"])
        self.refused = 0  # connections refused (wrong key or origin)
        self.bad_messages = 0  # page messages that were not understood (ignored)
        self._reports = reports
        self._counters = counters
        self._stopping: asyncio.Event | None = None
        self._pages = 0
        self._shown: dict[int, int] = {}  # page -> the scene version it was sent last
        self._assets = {path: _asset(path.lstrip("/")) for path in ASSETS}
        self._page = _asset(PAGE)

    # -- lifecycle ---------------------------------------------------------------------------
    async def main(self, commands: Connection, parent: int) -> None:
        """Listen, tell the session the port, then serve until stop, the session's end or its process's death."""
        loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        server = await serve(self._connection, self.host, self.port, process_request=self._http,
                             max_size=MAX_MESSAGE, compression=None, ping_interval=5, ping_timeout=10,
                             close_timeout=1, server_header=None)
        async with server:  # leaving it closes every page's connection and the listening socket
            self.port = server.sockets[0].getsockname()[1]
            cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
            if not self._report(("listening", self.port, cpus)):
                return
            loop.add_reader(commands.fileno(), self._commands, commands)
            watch = asyncio.create_task(self._watch_parent(parent))
            try:
                await self._stopping.wait()
                deadline = loop.time() + FLUSH_S
                while loop.time() < deadline and any(v != self.mirror.version for v in self._shown.values()):
                    await asyncio.sleep(0.01)  # the screen the session showed last reaches every page
            finally:
                loop.remove_reader(commands.fileno())
                watch.cancel()

    def _commands(self, commands: Connection) -> None:
        """The session's messages waiting in the pipe, in order; its end (EOF) stops this process."""
        try:
            while commands.poll():
                message = commands.recv()
                if message[0] == "stop":
                    self._stopping.set()
                    return
                reply = self.mirror.apply(message)
                if reply is not None:
                    self._report(reply)
        except (EOFError, OSError):
            self._stopping.set()  # the session's process is gone

    async def _watch_parent(self, parent: int) -> None:
        while os.getppid() == parent:
            await asyncio.sleep(PARENT_CHECK_S)
        self._stopping.set()  # adopted by another process: the session's died

    def _report(self, message: tuple) -> bool:
        if _tell(self._reports, message):
            return True
        self._stopping.set()
        return False

    def _refuse(self) -> None:
        self.refused += 1
        write_counters(self._counters, self.refused, self.bad_messages)

    def _bad(self) -> None:
        self.bad_messages += 1
        write_counters(self._counters, self.refused, self.bad_messages)

    # -- HTTP: the page, its assets, the checks before a WebSocket ---------------------------
    def _key_ok(self, query: str) -> bool:
        given = parse_qs(query).get("key", [""])[0]
        return hmac.compare_digest(given.encode(), self.secret.encode())

    def _host_ok(self, host: str | None) -> bool:
        """On loopback only a loopback Host is served (a page from elsewhere renamed to 127.0.0.1 is refused)."""
        if host is None:
            return False
        if self.host not in LOOPBACK:
            return True
        name = urlsplit(f"//{host}").hostname or ""
        return name in LOOPBACK

    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        parts = urlsplit(request.path)
        path = parts.path
        if not self._host_ok(request.headers.get("Host")):
            self._refuse()
            return _refuse(403, "Forbidden", "The display answers on its own address only.")
        if path == "/ws":
            if not self._key_ok(parts.query):
                self._refuse()
                return _refuse(403, "Forbidden", "The display key is wrong or missing.")
            origin, host = request.headers.get("Origin"), request.headers.get("Host")
            if origin is None or host is None or origin != f"http://{host}":
                self._refuse()
                return _refuse(403, "Forbidden", "The display accepts connections from its own page only.")
            return None  # go on with the WebSocket handshake
        if path in ("/", "/index.html"):
            if not self._key_ok(parts.query):
                self._refuse()
                return _refuse(403, "Forbidden", "The display key is wrong or missing: use the address the "
                                                 "session printed.")
            return _response(200, "OK", self._page, "text/html; charset=utf-8")
        if path in self._assets:
            return _response(200, "OK", self._assets[path], ASSETS[path] + "; charset=utf-8")
        return _refuse(404, "Not Found", "Not found.")

    # -- one page's connection ---------------------------------------------------------------
    async def _connection(self, ws: ServerConnection) -> None:
        self._pages += 1
        page = self._pages
        mirror = self.mirror
        mirror.connected(+1)
        self._report(("pages", mirror.pages, mirror.connections))
        sender = None
        try:
            await ws.send(json.dumps({"type": "hello", "page": page, "settings": self.settings}))
            pace = _Pace(1.0 / self.rate_hz)
            self._shown[page] = -1
            sender = asyncio.create_task(self._send(ws, pace, page))
            async for raw in ws:
                frame_ms = self._receive(page, raw)
                if frame_ms is not None:
                    pace.asked(frame_ms)
        except ConnectionClosed:
            pass
        finally:
            self._shown.pop(page, None)
            mirror.connected(-1)
            self._report(("pages", mirror.pages, mirror.connections))
            if sender is not None:
                sender.cancel()

    async def _send(self, ws: ServerConnection, pace: _Pace, page: int) -> None:
        """The scene when it changes and the latest tick: once per page frame, at most rate_hz.

        The page asks at every animation frame; the latest state leaves LEAD_S before its next
        frame is due (one frame interval later), so what is drawn is a few ms old. Without asking
        (a hidden tab) a page still gets one every 1/rate_hz s. A slow page asks less often:
        states are skipped, never queued.
        """
        mirror = self.mirror
        period = pace.period
        min_gap = PULL_GAP * period
        wanted = pace.wanted
        shown_version = -1
        last = 0  # the count of the state sent last (the slot's count is never 0 once written)
        clock = time.perf_counter
        sent_at = -math.inf
        try:
            while True:
                if not wanted.is_set():
                    try:
                        async with asyncio.timeout(max(0.0, sent_at + period - clock())):
                            await wanted.wait()
                    except TimeoutError:
                        pass
                asked = wanted.is_set()
                wanted.clear()
                wait = max(min_gap - (clock() - sent_at), pace.interval - LEAD_S if asked else 0.0)
                if wait > 0:
                    await asyncio.sleep(wait)
                version, scene = mirror.version, mirror.scene
                if version != shown_version:
                    await ws.send(json.dumps({"type": "scene", "scene": scene}, allow_nan=False))
                    shown_version = self._shown[page] = version
                state = mirror.state()
                if state is not None and state[0] != last:
                    last, _, t, theta, target, stamp = state
                    phase, text, left, since = mirror.phase_at(t)
                    await ws.send(json.dumps({
                        "type": "tick", "key": scene.get("key"), "t": t, "theta": _finite(theta),
                        "target": _finite(target), "w": stamp, "phase": phase, "text": text, "left": left,
                        "since": since,
                    }))  # fmt: skip
                sent_at = clock()
        except (ConnectionClosed, asyncio.CancelledError):
            return

    def _receive(self, page: int, raw: Any) -> float | None:
        """Hand a page's message on; its frame time [ms] when it asks for the next state (each frame), else None."""
        try:
            message = json.loads(raw)
        except (TypeError, ValueError):
            self._bad()
            return None
        if not isinstance(message, dict):
            self._bad()
            return None
        kind = message.get("type")
        if kind == "frame":
            if message.get("w") is not None:
                self.mirror.frame(page, message.get("key"), message.get("t"), message.get("theta"),
                               message.get("target"), message.get("w"), message.get("frame_ms"))
            frame_ms = message.get("frame_ms")
            return float(frame_ms) if isinstance(frame_ms, (int, float)) and not isinstance(frame_ms, bool) else 0.0
        if kind in ("rate", "confirm"):
            self._report(("answer", {**message, "page": page}))
            return None
        if kind == "ready":
            self._report(("ready", page))
            return None
        self._bad()
        return None


class _Pace:
    """One page's pacing: its request for a state, and its frame interval (smoothed from its reports)."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.interval = period
        self.wanted = asyncio.Event()

    def asked(self, frame_ms: float) -> None:
        if 4.0 <= frame_ms <= 100.0:  # a plausible refresh interval (a stalled frame is not the page's rate)
            self.interval = max(self.period * PULL_GAP, 0.9 * self.interval + 0.1 * frame_ms / 1e3)
        self.wanted.set()


def _finite(value: float) -> float | None:
    """JSON has no NaN: an absent value (no target) is null."""
    return value if isinstance(value, float) and math.isfinite(value) else None
