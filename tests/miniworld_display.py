"""A virtual X display for tests that render with OpenGL (Miniworld renders through pyglet).

:func:`virtual_display` keeps an existing ``DISPLAY``; without one it starts ``Xvfb`` on a free
display number (Xvfb picks it and reports it through ``-displayfd``) and points ``DISPLAY`` at
it. It also unsets ``PYOPENGL_PLATFORM`` (an EGL/OSMesa choice made for MuJoCo must not reach
the renderer). On exit it stops the server and restores both variables. ``.ci/prepare.sh``
installs Xvfb and Mesa GL.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from typing import IO

__all__ = ["XvfbError", "virtual_display"]

_START_TIMEOUT_S = 20.0
_ENV_KEYS = ("DISPLAY", "PYOPENGL_PLATFORM")


class XvfbError(RuntimeError):
    """Xvfb is missing or did not start."""


def _read_display_number(proc: subprocess.Popen, fd: int, log: IO[bytes], timeout: float) -> int:
    """Waits for Xvfb to write its display number (``-displayfd``) to ``fd``."""
    text = b""
    while not text.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], timeout)
        chunk = os.read(fd, 64) if ready else b""
        if not chunk:
            try:
                code = proc.wait(timeout=1)
            except subprocess.TimeoutExpired:
                code = None
            log.seek(0)
            err = log.read().decode(errors="replace")
            raise XvfbError(f"Xvfb reported no display number (timeout {timeout!r} s, exit code {code!r}): {err!r}")
        text += chunk
    return int(text.decode().strip())


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise XvfbError(
            "Xvfb is not installed and DISPLAY is unset: run .ci/prepare.sh (apt-get install xvfb), "
            "or set PYGLET_HEADLESS=true to render with EGL"
        )
    read_fd, write_fd = os.pipe()
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: a full pipe would stall the server
        try:
            proc = subprocess.Popen(
                [xvfb, "-displayfd", str(write_fd), "-screen", "0", "640x480x24", "-nolisten", "tcp"],
                pass_fds=(write_fd,),
                stdout=subprocess.DEVNULL,
                stderr=log,
            )
            os.close(write_fd)
            write_fd = -1
            try:
                number = _read_display_number(proc, read_fd, log, _START_TIMEOUT_S)
            except BaseException:
                _stop(proc)
                raise
        finally:
            os.close(read_fd)
            if write_fd >= 0:
                os.close(write_fd)
    return proc, f":{number}"


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _headless() -> bool:
    return os.environ.get("PYGLET_HEADLESS", "").lower() in ("1", "true", "yes")


@contextlib.contextmanager
def virtual_display() -> Iterator[str | None]:
    """Yields the ``DISPLAY`` to render on, starting (and later stopping) Xvfb when there is none.

    With ``PYGLET_HEADLESS=true`` (EGL rendering, no X server) nothing is started and ``None`` is
    yielded.

    Raises:
        XvfbError: no ``DISPLAY`` and Xvfb is missing or fails to start.
    """
    saved = {key: os.environ.get(key) for key in _ENV_KEYS}
    os.environ.pop("PYOPENGL_PLATFORM", None)
    proc = None
    try:
        if not os.environ.get("DISPLAY") and not _headless():
            proc, os.environ["DISPLAY"] = _start_xvfb()
        yield os.environ.get("DISPLAY")
    finally:
        if proc is not None:
            _stop(proc)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
