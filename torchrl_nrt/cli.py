"""The ``nrt`` command: check and draw reward-machine files.

Usage::

    nrt check FILE [--strict] [--json] [--propositions a,b,c] [--exclusive a,c ...]
    nrt draw FILE -o OUT.png

``nrt check`` prints the machine's summary and exits 0; on a bad file it prints the error (with the
line number) to stderr and exits 1. Overlapping edges are warnings (on stderr) unless ``--strict``.

Examples:
    >>> import contextlib, io, json, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "m.rm"
    >>> _ = path.write_text("0\\n[1]\\n(0, 1, 'a', ConstantRewardFunction(1))\\n")
    >>> out = io.StringIO()
    >>> with contextlib.redirect_stdout(out):
    ...     code = main(["check", str(path), "--json"])
    >>> code, json.loads(out.getvalue())["num_edges"]
    (0, 1)
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine

__all__ = ["build_parser", "main", "summary"]


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``nrt``."""
    parser = argparse.ArgumentParser(prog="nrt", description="Reward machines for TorchRL (torchrl_nrt).")
    sub = parser.add_subparsers(dest="command", required=True)

    def machine_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("file", help="a reward machine in the text format")
        p.add_argument("--strict", action="store_true", help="overlapping edges are errors, not warnings")
        p.add_argument("--propositions", type=_names, default=None, help="declared proposition order, comma-separated")
        p.add_argument(
            "--exclusive",
            type=_names,
            action="append",
            default=[],
            help="a group of mutually exclusive propositions, comma-separated (repeatable)",
        )

    check = sub.add_parser("check", help="parse a machine and print its summary")
    machine_args(check)
    check.add_argument("--json", action="store_true", help="print one JSON object")
    draw = sub.add_parser("draw", help="draw a machine to an image file")
    machine_args(draw)
    draw.add_argument("-o", "--output", required=True, help="output image (.png, .svg, .pdf)")
    return parser


def _load(args: argparse.Namespace) -> RewardMachine:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rm = RewardMachine.from_file(
            args.file, strict=args.strict, propositions=args.propositions, exclusive=args.exclusive
        )
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return rm


def summary(rm: RewardMachine) -> dict[str, object]:
    """The machine's summary, as ``nrt check --json`` prints it."""
    return {
        "initial_state": rm.initial_state,
        "states": list(rm.states),
        "terminal_states": list(rm.terminal_states),
        "propositions": list(rm.propositions),
        "num_edges": len(rm.edges),
    }


def _check(args: argparse.Namespace) -> int:
    info = summary(_load(args))
    if args.json:
        print(json.dumps(info))
    else:
        print(f"initial state:   {info['initial_state']}")
        print(f"states:          {info['states']}")
        print(f"terminal states: {info['terminal_states']}")
        print(f"propositions:    {info['propositions']}")
        print(f"edges:           {info['num_edges']}")
    return 0


def _draw(args: argparse.Namespace) -> int:
    out = _load(args).draw(args.output)
    print(out)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``nrt`` with ``argv`` (default: the process arguments); returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return {"check": _check, "draw": _draw}[args.command](args)
    except (NRTError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
