"""The page's web server: aiohttp on its own event loop in a background thread of the launching
process, serving the page's files and the event log as server-sent events (``/events``).

A browser that connects gets the whole log from its start (or from ``Last-Event-ID`` when it
reconnects), then each new event as it is appended; each SSE message's id is its index in the log.
"""
from __future__ import annotations

import asyncio
import threading
from importlib import resources

from splitinfer.core.errors import UserError
from splitinfer.dashboard.feed import EventFeed

#: The page's files (shipped in the package), by URL path
FILES = {"/": ("index.html", "text/html"), "/app.js": ("app.js", "text/javascript"),
         "/style.css": ("style.css", "text/css")}
KEEPALIVE_S = 15.0


def require_aiohttp():
    """The ``aiohttp`` module, or a one-line error saying which extra installs it."""
    try:
        import aiohttp.web
    except ImportError:
        raise UserError("--dashboard needs aiohttp: pip install 'splitinfer[dashboard]'") from None
    return aiohttp


def _static(name: str) -> bytes:
    return resources.files("splitinfer.dashboard").joinpath("static", name).read_bytes()


class DashboardServer:
    """Serve ``feed`` at http://HOST:PORT/ until :meth:`stop` (port 0: a free port)."""

    def __init__(self, feed: EventFeed, host: str = "127.0.0.1", port: int = 0) -> None:
        require_aiohttp()
        self.feed, self.host, self.port = feed, host, port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._stop_event: asyncio.Event | None = None
        self._closing = False
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> str:
        """Bind and serve in a daemon thread; the page's URL (a bind error is one line)."""
        self._thread = threading.Thread(target=self._serve, name="splitinfer-dashboard", daemon=True)
        self._thread.start()
        if not self._started.wait(30):
            raise UserError(f"--dashboard did not start serving on {self.host}:{self.port} within 30 s")
        if self._error is not None:
            raise UserError(f"--dashboard cannot serve on {self.host}:{self.port}: {self._error}")
        self.feed.on_append = self._notify
        return self.url

    def stop(self) -> None:
        """Close every event stream and the server; returns once the thread has ended."""
        self.feed.on_append = None
        loop = self._loop
        if loop is not None and self._thread is not None and self._thread.is_alive():
            loop.call_soon_threadsafe(self._shutdown)
            self._thread.join(10)

    # -- in the server's thread -------------------------------------------------------------
    def _notify(self) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._wake_all)
            except RuntimeError:  # the loop closed in between
                pass

    def _wake_all(self) -> None:
        wake, self._wake = self._wake, asyncio.Event()
        wake.set()

    def _shutdown(self) -> None:
        self._closing = True
        self._wake_all()
        self._stop_event.set()

    def _serve(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported by start() or ignored at exit
            self._error = exc
            self._started.set()

    async def _main(self) -> None:
        from aiohttp import web

        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._stop_event = asyncio.Event()
        app = web.Application()
        for path in FILES:
            app.router.add_get(path, self._file)
        app.router.add_get("/events", self._events)
        runner = web.AppRunner(app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            try:
                await site.start()
            except OSError as exc:
                self._error = exc.strerror or exc
                self._started.set()
                return
            self.port = runner.addresses[0][1]
            self._started.set()
            await self._stop_event.wait()
        finally:
            await runner.cleanup()

    async def _file(self, request):
        from aiohttp import web

        name, ctype = FILES[request.path]
        return web.Response(body=_static(name), content_type=ctype, headers={"Cache-Control": "no-store"})

    async def _events(self, request):
        from aiohttp import web

        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store",
                                           "X-Accel-Buffering": "no"})
        await resp.prepare(request)
        last = request.headers.get("Last-Event-ID", "")
        index = int(last) + 1 if last.isdigit() else 0
        try:
            while not self._closing:
                wake = self._wake
                events = self.feed.since(index)
                if events:
                    chunk = "".join(f"id: {index + i}\ndata: {e}\n\n" for i, e in enumerate(events))
                    index += len(events)
                    await resp.write(chunk.encode())
                    continue
                try:
                    await asyncio.wait_for(wake.wait(), KEEPALIVE_S)
                except asyncio.TimeoutError:
                    await resp.write(b": keepalive\n\n")
        except ConnectionResetError:  # the browser went away
            pass
        return resp
