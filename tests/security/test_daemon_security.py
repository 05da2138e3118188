"""``gcs run`` with signing and the API token, as an operator starts it (a subprocess).

Both vehicles are signed ``python -m sitl`` processes reached on SERIAL1 (the radio port,
where ArduPilot drops unsigned frames), so the links only work if the daemon signs.
"""

from __future__ import annotations

import hashlib
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time

import httpx

from tests.helpers.sitl_proc import start_sitl
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
KEY_HEX = "5a" * 32


def _read_lines(stream, lines: list[str]) -> None:
    for raw in iter(stream.readline, ""):
        lines.append(raw.rstrip())


def _start_gcs(copter_url: str, rover_url: str, out: pathlib.Path, key: pathlib.Path, *extra: str):
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "run", "--copter", copter_url, "--rover", rover_url, "--out", str(out),
         "--api-port", "0", "--signing-key-file", str(key), "--no-fly", "--no-drive", *extra],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    threading.Thread(target=_read_lines, args=(proc.stderr, lines), daemon=True).start()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        for ln in lines:
            if m := re.search(r"status API: (http://\S+)/status", ln):
                return proc, lines, m.group(1)
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("gcs run did not announce its API:\n" + "\n".join(lines[-20:]))


def _stop(proc) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise


def _wait_connected(url: str, timeout: float = 30.0) -> dict:
    """Both vehicles connected and streaming positions: sitl streams nothing but HEARTBEAT until
    asked, so a position means the daemon's (signed) stream requests were obeyed."""
    status: dict = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = httpx.get(f"{url}/status", timeout=5).json()
        vs = status["vehicles"]
        if all(vs.get(r, {}).get("link", {}).get("connected") and vs[r].get("position") for r in ("copter", "rover")):
            return status
        time.sleep(0.3)
    raise AssertionError(f"vehicles not connected: {status.get('vehicles')} {status.get('notes', [])[-5:]}")


@pytest.mark.slow
def test_gcs_run_signs_both_links_and_guards_the_api(tmp_path):
    key = tmp_path / "signing.key"
    key.write_text(KEY_HEX + "\n")
    key.chmod(0o600)
    out = tmp_path / "out"
    signed = ["--signing-key-file", str(key)]
    with start_sitl("copter", extra=signed) as copter, start_sitl("rover", extra=[*signed, "--sysid", "2"]) as rover:
        proc, lines, url = _start_gcs(copter.url_serial1, rover.url_serial1, out, key)
        try:
            status = _wait_connected(url)
            token_file = out / "api_token"
            token = token_file.read_text().strip()
            assert token_file.stat().st_mode & 0o777 == 0o600
            assert sum(token in ln for ln in lines) == 1, "the token is shown exactly once"
            assert token not in httpx.get(f"{url}/status").text
            assert KEY_HEX not in "\n".join(lines) and KEY_HEX not in str(status)
            r = httpx.post(f"{url}/route/replan")
            assert r.status_code == 401 and r.json()["error"] == "unauthorized"
            r = httpx.post(f"{url}/route/replan", params={"reason": "test"}, headers={"Authorization": f"Bearer {token}"})
            assert r.status_code == 202
            notes = httpx.get(f"{url}/status").json()["notes"]
            assert any("route replan requested: test" in n for n in notes)
            assert not any("unsigned" in n for n in notes), notes
        finally:
            assert _stop(proc) == 0
        proc, lines, url = _start_gcs(copter.url_serial1, rover.url_serial1, out, key)  # second start
        try:
            _wait_connected(url)
            assert (out / "api_token").read_text().strip() == token
            assert not any(token in ln for ln in lines), "the token is shown only when it is made"
        finally:
            assert _stop(proc) == 0


@pytest.mark.slow
def test_gcs_run_with_a_wrong_key_connects_nothing_and_says_why(tmp_path):
    good = tmp_path / "good.key"
    good.write_text(KEY_HEX)
    good.chmod(0o600)
    wrong = tmp_path / "wrong.key"
    wrong.write_text(hashlib.sha256(b"other").hexdigest())
    wrong.chmod(0o600)
    config = tmp_path / "gcs.json"
    config.write_text('{"connect_timeout_s": 3, "retry_delay_s": 0.5}')
    with start_sitl("copter", extra=["--signing-key-file", str(good)]) as copter:
        proc, _, url = _start_gcs(copter.url_serial1, copter.url_serial2, tmp_path / "out", wrong, "--config", str(config))
        try:
            deadline = time.monotonic() + 30
            copter_status: dict = {}
            while time.monotonic() < deadline:
                copter_status = httpx.get(f"{url}/status", timeout=5).json()["vehicles"].get("copter", {})
                if "signing key mismatch" in (copter_status.get("error") or ""):
                    break
                time.sleep(0.3)
            assert "unsigned or badly signed (signing key mismatch?)" in (copter_status.get("error") or ""), copter_status
            assert not copter_status["link"]["connected"]
        finally:
            assert _stop(proc) == 0


def test_gcs_run_refuses_a_world_readable_key(tmp_path):
    key = tmp_path / "k"
    key.write_text(KEY_HEX)
    key.chmod(0o644)
    r = subprocess.run([sys.executable, "-m", "gcs", "run", "--signing-key-file", str(key), "--out", str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2
    assert f"signing key file {key}: mode 0644" in r.stderr and "chmod 600" in r.stderr
    assert KEY_HEX not in r.stdout + r.stderr
