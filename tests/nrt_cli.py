"""The ``nrt`` command for tests: in this process (``nrt``) or as its own Python process (``nrt_process``).

Both return a :class:`subprocess.CompletedProcess` with the exit code, stdout and stderr. ``nrt``
calls :func:`torchrl_nrt.cli.main` with ``sys.stdout``/``sys.stderr`` captured (an argparse
refusal's ``SystemExit`` becomes the exit code), which skips the interpreter start and the imports
a process pays; ``nrt_process`` runs ``python -m torchrl_nrt.cli``, what the console script runs,
and is kept for the tests of the command as a program (exit status, environment).
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
from collections.abc import Mapping

from torchrl_nrt.cli import main

__all__ = ["nrt", "nrt_process"]


def nrt(*args: str) -> subprocess.CompletedProcess:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exit_:  # argparse refuses the arguments
            code = exit_.code if isinstance(exit_.code, int) else 1
    return subprocess.CompletedProcess(["nrt", *args], code, out.getvalue(), err.getvalue())


def nrt_process(*args: str, env: Mapping[str, str] | None = None) -> subprocess.CompletedProcess:
    """``env``: the process's environment variables (``None``: this process's)."""
    return subprocess.run(
        [sys.executable, "-m", "torchrl_nrt.cli", *args], capture_output=True, text=True, timeout=120, env=env
    )
