"""``workbench serve --workers N``: tabs spread over N server processes behind one port.

One Python process draws all its tabs under one interpreter lock, so on a machine with several
cores the tabs of one server queue for it. With ``--workers N`` the command starts N ordinary
``workbench serve`` processes on free loopback ports and itself only forwards connections: each
new browser connection is read up to the end of its HTTP request head and handed, unchanged,
to a worker -- a websocket (a tab's session) to the worker with the fewest open tabs, a plain
HTTP request (the page's files, the same in every worker) to the next worker in turn. Bytes are
then copied both ways until either side closes. Each worker records its own tabs into the same
sessions folder (folder names are unique). With at least N usable CPUs, worker ``i`` runs on the
``i``-th (``serve --cpu``, see :mod:`workbench.server.affinity`: a worker's redraws then start on
warm caches). Ctrl-C or SIGTERM stops the front and every worker;
the exit code is the first non-zero one of the workers, else 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from typing import IO

from workbench.server.affinity import worker_cpus

URL_LINE = re.compile(r"serving on http://127\.0\.0\.1:(\d+)")
EXIT_WITH_PARENT = "WORKBENCH_EXIT_WITH_PARENT"
"""Set to the front's pid for each worker: it ends when the front dies, even by ``kill -9``
(workbench.lifeline)."""
HEAD_LIMIT = 64 * 1024
"""The longest HTTP request head forwarded (bytes); longer requests are dropped."""
CHUNK = 256 * 1024
WEBSOCKET = re.compile(rb"^upgrade:\s*websocket", re.IGNORECASE | re.MULTILINE)


class Worker:
    """One ``workbench serve`` child on a free loopback port; its stdout echoed by a thread.

    Parameters
    ----------
    index : the worker's number (prefix of its output lines)
    serve_args : the ``serve`` arguments other than ``--host``, ``--port`` and ``--workers``
    """

    def __init__(self, index: int, serve_args: Sequence[str], timeout: float = 300.0) -> None:
        self.index = index
        self.process = subprocess.Popen(
            [sys.executable, "-m", "workbench", "serve", *serve_args, "--host", "127.0.0.1",
             "--port", "0"],
            stdout=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", EXIT_WITH_PARENT: str(os.getpid())},
            # Its own process group: a terminal's Ctrl-C reaches only the front, which then
            # stops each worker exactly once (a second SIGINT could interrupt its shutdown).
            start_new_session=True,
        )
        self.port: int | None = None
        self._ready = threading.Event()
        self._echo = threading.Thread(target=self._read, args=(self.process.stdout,), daemon=True)
        self._echo.start()
        if not self._ready.wait(timeout) or self.port is None:
            self.process.kill()
            raise RuntimeError(f"worker {index} did not start (exit {self.process.wait()})")
        self.tabs = 0

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            match = URL_LINE.search(line)
            if match and self.port is None:
                self.port = int(match.group(1))
                self._ready.set()
                continue  # the front prints the one URL users open
            if line.startswith(("╭", "│", "╰")):
                continue  # viser's banner names the worker's own port, not the one to open
            if "recording sessions under" in line and self.index > 0:
                continue  # said once, by the first worker
            print(f"workbench: [worker {self.index}] {line.removeprefix('workbench: ')}",
                  end="", flush=True)
        self._ready.set()  # exited before serving: the waiter sees port None

    def stop(self, timeout: float = 60.0) -> int:
        """SIGINT the worker (its clean shutdown) and wait; returns its exit code."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.process.send_signal(signal.SIGINT)
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        self._echo.join(5)
        return code


class Front:
    """The forwarding front: routes each connection to a worker (see the module docstring)."""

    def __init__(self, workers: Sequence[Worker]) -> None:
        self.workers = list(workers)
        self._next = 0

    def pick(self, is_tab: bool) -> Worker:
        """The worker for a new connection: a tab (websocket) goes to the worker with the fewest
        tabs, anything else to the next worker in turn."""
        if is_tab:
            return min(self.workers, key=lambda w: (w.tabs, w.index))
        worker = self.workers[self._next % len(self.workers)]
        self._next += 1
        return worker

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await reader.readuntil(b"\r\n\r\n")
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
            writer.close()
            return
        is_tab = WEBSOCKET.search(head) is not None
        worker = self.pick(is_tab)
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", worker.port)
        except OSError:
            writer.close()
            return
        worker.tabs += is_tab
        try:
            up_writer.write(head)
            await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))
        finally:
            worker.tabs -= is_tab
            for stream in (writer, up_writer):
                stream.close()


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Copy ``reader`` to ``writer`` until end of stream (then half-close ``writer``)."""
    try:
        while chunk := await reader.read(CHUNK):
            writer.write(chunk)
            await writer.drain()
        if writer.can_write_eof():
            writer.write_eof()
    except (ConnectionError, OSError):
        pass


def serve_workers(host: str, port: int, n_workers: int, serve_args: Sequence[str]) -> int:
    """Run ``n_workers`` workers behind ``host:port`` until SIGINT or SIGTERM.

    Returns
    -------
    the exit code: the first non-zero exit code of a worker, else 0
    """
    workers: list[Worker] = []
    codes: list[int] = []
    try:
        for i, cpu in enumerate(worker_cpus(n_workers)):
            pinned = [] if cpu is None else ["--cpu", str(cpu)]
            workers.append(Worker(i, [*serve_args, *pinned]))
        asyncio.run(_serve(host, port, workers))
    finally:
        print("workbench: shutting down", flush=True)
        codes = [worker.stop() for worker in workers]
    return next((code for code in codes if code), 0)


async def _serve(host: str, port: int, workers: list[Worker]) -> int:
    front = Front(workers)
    server = await asyncio.start_server(front.handle, host, port, limit=HEAD_LIMIT)
    bound = server.sockets[0].getsockname()[1]
    shown = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
    print(f"workbench: serving on http://{shown}:{bound} ({len(workers)} workers, Ctrl-C to stop)",
          flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with server:
        await stop.wait()
    return 0
