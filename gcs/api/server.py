"""Run the API with uvicorn inside the caller's event loop (the daemon's TaskGroup) or a thread."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading
from collections.abc import Iterator

import uvicorn
from fastapi import FastAPI

__all__ = ["ApiServer"]

logger = logging.getLogger(__name__)


class ApiServer:
    """A uvicorn server on a socket bound up front (``port=0`` picks a free port).

    Parameters
    ----------
    app : FastAPI
        From :func:`gcs.api.create_app`.
    host : str
        Interface to bind (default loopback).
    port : int
        TCP port; 0 = any free port, read back from :attr:`port`.
    graceful_s : float
        How long open streams (``/events``) may take to finish on stop.

    Examples
    --------
    In the daemon::

        server = ApiServer(create_app(store), port=8080)
        tg.create_task(server.serve())
        ...
        server.stop()
    """

    def __init__(self, app: FastAPI, *, host: str = "127.0.0.1", port: int = 0, graceful_s: float = 2.0):
        self.app = app
        self.host = host
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise OSError(exc.errno, f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._sock.listen(128)
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", lifespan="off", access_log=False,
                                timeout_graceful_shutdown=graceful_s)
        self._server = uvicorn.Server(config)
        self._server.install_signal_handlers = lambda: None  # the daemon / CLI owns the signals

    @property
    def url(self) -> str:
        """Base URL, e.g. ``http://127.0.0.1:8080``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    async def serve(self) -> None:
        """Serve until :meth:`stop`; closes the socket at the end."""
        logger.info("status API on %s", self.url)
        try:
            await self._server.serve(sockets=[self._sock])
        finally:
            self._sock.close()

    @property
    def is_started(self) -> bool:
        """Whether uvicorn has finished starting up."""
        return bool(self._server.started)

    async def wait_started(self, timeout: float = 10.0) -> None:
        """Wait until the server accepts connections."""
        async with asyncio.timeout(timeout):
            while not self._server.started:
                await asyncio.sleep(0.01)

    def stop(self) -> None:
        """Ask the server to shut down (thread-safe)."""
        self._server.should_exit = True

    @contextlib.contextmanager
    def running_in_thread(self, timeout: float = 10.0) -> Iterator[ApiServer]:
        """Run in a background thread with its own event loop for the ``with`` block."""
        errors: list[BaseException] = []

        def run() -> None:
            try:
                asyncio.run(self.serve())
            except BaseException as exc:  # noqa: BLE001 - reported to the caller below
                errors.append(exc)

        thread = threading.Thread(target=run, name=f"api-{self.port}", daemon=True)
        thread.start()
        deadline = threading.Event()
        waited = 0.0
        while not self._server.started and thread.is_alive() and waited < timeout:
            deadline.wait(0.01)
            waited += 0.01
        if not self._server.started:
            self.stop()
            thread.join(timeout)
            raise RuntimeError(f"API server did not start on {self.url}: {errors[0] if errors else 'timeout'}")
        try:
            yield self
        finally:
            self.stop()
            thread.join(timeout)
            if thread.is_alive():
                logger.warning("API server thread on %s did not stop within %.1f s", self.url, timeout)
