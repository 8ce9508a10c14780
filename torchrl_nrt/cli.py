"""The ``nrt`` command: check and draw reward-machine files.

Usage::

    nrt check FILE [--strict] [--json] [--propositions a,b,c] [--exclusive a,c ...]
    nrt draw FILE -o OUT.png [--match TARGET [--approximate]]
    nrt match SOURCE TARGET [--json] [--approximate]
    nrt translate --source ARTIFACT.json --target TARGET.rm -o TABLE.json [--gamma G] [--scale S] [--approximate]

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
    draw.add_argument("--match", metavar="TARGET", default=None, help="also draw TARGET below FILE, with the match")
    draw.add_argument("--approximate", action="store_true", help="with --match: fall back to an approximate map")
    matcher = sub.add_parser("match", help="match a source machine to a target machine")
    matcher.add_argument("source", help="the source machine (.rm)")
    matcher.add_argument("target", help="the target machine (.rm)")
    matcher.add_argument("--json", action="store_true", help="print one JSON object")
    matcher.add_argument("--approximate", action="store_true", help="fall back to an approximate map")
    trans = sub.add_parser("translate", help="write the target's translated reward table")
    trans.add_argument("--source", required=True, help="a source artifact (JSON, from the source recipe)")
    trans.add_argument("--target", required=True, help="the target machine (.rm)")
    trans.add_argument("-o", "--output", required=True, help="the table (JSON)")
    trans.add_argument("--gamma", type=float, default=None, help="shaping discount (default: the source's)")
    trans.add_argument("--scale", type=float, default=1.0, help="factor on the translated potentials")
    trans.add_argument("--approximate", action="store_true", help="fall back to an approximate map")
    return parser


def _read(path: str, **options: object) -> RewardMachine:
    """Loads a machine, printing its overlap warnings to stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rm = RewardMachine.from_file(path, **options)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return rm


def _load(args: argparse.Namespace) -> RewardMachine:
    return _read(args.file, strict=args.strict, propositions=args.propositions, exclusive=args.exclusive)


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
    if args.match is None:
        print(_load(args).draw(args.output))
        return 0
    from torchrl_nrt.rm.graph import draw_match
    from torchrl_nrt.translation import match

    source, target = _load(args), _read(args.match)
    found = match(source, target, approximate=args.approximate)
    print(draw_match(source, target, found.state_map, args.output, title=f"{found.kind} match (score {found.score})"))
    return 0


def _match(args: argparse.Namespace) -> int:
    from torchrl_nrt.translation import match

    found = match(_read(args.source), _read(args.target), approximate=args.approximate)
    if args.json:
        print(json.dumps(found.to_json()))
        return 0
    print(f"kind:  {found.kind} (score {found.score})")
    for t, s in found.state_map.items():
        print(f"state {t} -> {s if s is not None else '-'}")
    for t, s in found.proposition_map.items():
        print(f"proposition {t} -> {s if s is not None else '-'}")
    return 0


def _translate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from torchrl_nrt.translation import match
    from torchrl_nrt.translation.artifact import SourceArtifact
    from torchrl_nrt.translation.translate import translate

    artifact = SourceArtifact.load(args.source)
    target = _read(args.target)
    found = match(artifact.rm, target, approximate=args.approximate)
    gamma = artifact.gamma if args.gamma is None else args.gamma
    table = translate(artifact.potentials, found, target, gamma=gamma, scale=args.scale)
    out = Path(args.output)
    out.write_text(json.dumps({**table.to_json(target), "match": found.to_json()}, indent=2) + "\n", encoding="utf-8")
    print(f"{found.kind} match; wrote {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``nrt`` with ``argv`` (default: the process arguments); returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return {"check": _check, "draw": _draw, "match": _match, "translate": _translate}[args.command](args)
    except (NRTError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
