"""Drive a real headless Chromium over the DevTools protocol on a pipe (``--remote-debugging-pipe``).

No websocket library is needed: Chromium reads NUL-terminated JSON commands from fd 3 and
writes NUL-terminated JSON replies/events to fd 4. ``--virtual-time-budget`` cannot be used
for a page holding an EventSource open (virtual time waits for the never-ending request), so
tests poll the page with ``Runtime.evaluate`` instead.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import pathlib
import select
import subprocess
import time
from typing import Any

__all__ = ["CHROMIUM", "Chromium", "ChromiumError"]

CHROMIUM = os.environ.get("GCS_CHROMIUM", "/usr/bin/chromium")  # Debian's chromium package
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--hide-scrollbars", "--remote-debugging-pipe")


def _above_4(fd: int) -> int:
    """The same pipe end on a descriptor > 4, so renumbering it to 3 / 4 cannot clash."""
    new = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
    os.close(fd)
    return new


class ChromiumError(RuntimeError):
    """Chromium died, answered with an error, or did not answer in time."""


class Chromium:
    """One headless Chromium with one page; use as a context manager.

    Parameters
    ----------
    profile : pathlib.Path
        Fresh user-data directory (under the test's ``tmp_path``).
    width, height : int
        Window size in CSS pixels.
    """

    def __init__(self, profile: pathlib.Path, *, width: int = 1280, height: int = 900, binary: str = CHROMIUM):
        # Chromium's stderr, quoted in the error when it dies
        self._log = profile.with_name(profile.name + ".log")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        to_child_r, from_child_w = _above_4(to_child_r), _above_4(from_child_w)
        cmd = [binary, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"]
        # the child must see the pipes as fd 3 (commands) and fd 4 (replies): bash renumbers them
        # (dash only knows fds 0-9; no preexec_fn: the test process runs uvicorn in a thread)
        script = f'exec "$@" 3<&{to_child_r} 4>&{from_child_w} {to_child_r}<&- {from_child_w}>&-'
        with self._log.open("wb") as log:
            self.proc = subprocess.Popen(["/bin/bash", "-c", script, "bash", *cmd], stdin=subprocess.DEVNULL,
                                         stdout=subprocess.DEVNULL, stderr=log,
                                         pass_fds=(to_child_r, from_child_w))
        os.close(to_child_r)
        os.close(from_child_w)
        self._size = (width, height)
        self._buf = b""
        self._next_id = 0
        self.session: str | None = None

    def __enter__(self) -> Chromium:  # noqa: PYI034
        try:
            targets = self.call("Target.getTargets")["targetInfos"]
            page = next(t for t in targets if t["type"] == "page")
            self.session = self.call("Target.attachToTarget", targetId=page["targetId"], flatten=True)["sessionId"]
            self.call("Page.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=self._size[0], height=self._size[1],
                      deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the browser (politely, then by force)."""
        if self.proc.poll() is None:
            try:
                self.call("Browser.close", _session=False, timeout_s=3.0)
            except (ChromiumError, OSError):
                pass
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass

    def call(self, method: str, *, _session: bool = True, timeout_s: float = 10.0, **params: Any) -> dict:
        """Send one DevTools command and return its ``result``."""
        self._next_id += 1
        msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params}
        if _session and self.session:
            msg["sessionId"] = self.session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            reply = self._read(deadline, method)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise ChromiumError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def _read(self, deadline: float, method: str) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ChromiumError(f"{method}: no answer from chromium in time")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if ready:
                chunk = os.read(self._from_child, 1 << 20)
                if not chunk:
                    tail = self._log.read_text(errors="replace")[-1500:] if self._log.exists() else ""
                    raise ChromiumError(f"{method}: chromium exited (rc={self.proc.poll()}): {tail}")
                self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def navigate(self, url: str) -> None:
        """Open ``url`` in the page."""
        result = self.call("Page.navigate", url=url)
        if result.get("errorText"):
            raise ChromiumError(f"cannot open {url}: {result['errorText']}")

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise ChromiumError(f"{expression!r} threw: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def wait_for(self, expression: str, *, timeout_s: float = 10.0, poll_s: float = 0.1) -> Any:
        """Poll until the expression is truthy; return its value."""
        deadline = time.monotonic() + timeout_s
        value: Any = None
        while time.monotonic() < deadline:
            try:
                value = self.evaluate(expression)
            except ChromiumError as exc:  # e.g. no document.body yet while the page loads
                value = exc
            if value and not isinstance(value, ChromiumError):
                return value
            time.sleep(poll_s)
        raise ChromiumError(f"{expression!r} still {value!r} after {timeout_s} s")

    def dom(self) -> str:
        """The current DOM as HTML (after scripts ran)."""
        return self.evaluate("document.documentElement.outerHTML")

    def screenshot(self, path: pathlib.Path) -> pathlib.Path:
        """Save a PNG of the viewport."""
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        return path
