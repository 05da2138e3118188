"""Real file-system faults for tests: a read-only folder and a full one.

A read-only folder is a ``chmod 0500`` folder for a normal user; root ignores that, so for
root it is a tmpfs mounted read-only. A full folder is a tiny tmpfs (root only). When the
machine allows neither, the tests that need them skip and say why.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import subprocess
from collections.abc import Iterator


def _mount(args: list[str]) -> bool:
    try:
        r = subprocess.run(["mount", *args], capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def _umount(path: pathlib.Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=10, check=False)


@contextlib.contextmanager
def read_only_dir(base: pathlib.Path, files: dict[str, bytes] | None = None) -> Iterator[pathlib.Path | None]:
    """A folder holding ``files`` that nobody (not even root) may write to; None if impossible."""
    d = base / "ro"
    d.mkdir()
    for name, data in (files or {}).items():
        (d / name).write_bytes(data)
    if os.geteuid() != 0:
        d.chmod(0o500)
        try:
            yield d
        finally:
            d.chmod(0o700)
        return
    if not _mount(["-t", "tmpfs", "-o", "size=4m", "tmpfs", str(d)]):
        yield None
        return
    try:
        for name, data in (files or {}).items():
            (d / name).write_bytes(data)
        if not _mount(["-o", "remount,ro", str(d)]):
            yield None
            return
        yield d
    finally:
        _umount(d)


@contextlib.contextmanager
def full_dir(base: pathlib.Path, size_kb: int = 64,
             files: dict[str, bytes] | None = None) -> Iterator[pathlib.Path | None]:
    """A tmpfs of ``size_kb`` holding ``files`` (root only); None if it cannot be mounted."""
    d = base / "full"
    d.mkdir()
    if os.geteuid() != 0 or not _mount(["-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(d)]):
        yield None
        return
    try:
        for name, data in (files or {}).items():
            (d / name).write_bytes(data)
        yield d
    finally:
        _umount(d)
