r"""The ``nrt`` command: check and draw reward-machine files.

Usage::

    nrt check FILE [--strict] [--json] [--env NAME] [--propositions a,b,c] [--exclusive a,c ...]
    nrt draw FILE -o OUT.png [--match TARGET [--approximate]]
    nrt match SOURCE TARGET [--json] [--approximate] [--explain]
    nrt translate --source ARTIFACT.json --target TARGET.rm -o TABLE.json [--shaping auto|progress|paper] [--gamma G]
                  [--scale S] [--fraction F] [--failure P] [--terminal-potential keep|zero] [--approximate]
    nrt generate --env-description FILE --base-url URL --model NAME -o OUT_DIR [--key NAME[:SIZE][=TEXT] ...]
                 [--env ENV] [--name NAME] [--max-attempts N] [--dry-run] [--api-key-env VAR] [--timeout S]

``nrt generate`` asks a language model behind an OpenAI-compatible endpoint for a reward machine
and its labeler (see ``docs/generation.md``); it writes ``OUT_DIR/machine.rm`` and
``OUT_DIR/labeler.json`` and prints the transcript's path. ``--dry-run`` prints the prompts only.

``nrt check`` prints the machine's summary and exits 0; on a bad file it prints the error (with the
line number) to stderr and exits 1. Overlapping edges and the lints of :mod:`torchrl_nrt.rm.lint`
(unreachable states, dead ends, terminal states never entered, propositions used once) are
warnings on stderr, each naming the line, unless ``--strict`` makes them errors (exit 1). With
``--env NAME`` a machine proposition the env's labeler does not produce is an error. ``--json``
prints one JSON object on stdout: the summary with its ``findings``, or ``{"error": ..., "line": N}``
for a refused file.

Examples:
    >>> import contextlib, io, json, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "m.rm"
    >>> _ = path.write_text("0\n[1]\n(0, 1, 'a', ConstantRewardFunction(1))\n")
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
from typing import TYPE_CHECKING

from torchrl_nrt.errors import NRTError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.rm.reward_table import TERMINAL_POTENTIALS

if TYPE_CHECKING:
    from torchrl_nrt.generation import Task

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
    check.add_argument("--env", default=None, help="an env name: its labeler must produce every proposition")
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
    matcher.add_argument("--explain", action="store_true", help="also say which target edges the map keeps")
    trans = sub.add_parser("translate", help="write the target's translated reward table")
    trans.add_argument("--source", required=True, help="a source artifact (JSON, from the source recipe)")
    trans.add_argument("--target", required=True, help="the target machine (.rm)")
    trans.add_argument("-o", "--output", required=True, help="the table (JSON)")
    trans.add_argument(
        "--shaping", choices=("auto", "progress", "paper"), default="auto",
        help="auto (default: progress on machines without cycles, else paper), progress milestones, or Eq. 7 as printed"
    )
    trans.add_argument(
        "--gamma", type=float, default=None, help="shaping discount (default: 1 for progress, the source's for paper)"
    )
    trans.add_argument("--scale", type=float, default=1.0, help="factor on the translated potentials")
    trans.add_argument(
        "--fraction", type=float, default=0.5, help="progress: the potentials' span as a share of the task reward"
    )
    trans.add_argument(
        "--failure", type=float, default=0.1,
        help="progress: the failure penalty as a share of the task reward (a fall, a step into a trap; 0: none)"
    )
    trans.add_argument(
        "--terminal-potential", choices=TERMINAL_POTENTIALS, default=None,
        help="keep: an episode's end keeps φ(u'); zero: φ = 0 on termination (Eq. 7); "
        "default: keep for progress, zero for paper"
    )
    trans.add_argument(
        "--agent-gamma", type=float, default=None, help="progress: the learner's discount (γ_R on machines with cycles)"
    )
    trans.add_argument("--approximate", action="store_true", help="fall back to an approximate map")
    _generate_args(sub.add_parser("generate", help="generate a machine and its labeler with a language model"))
    return parser


def _generate_args(gen: argparse.ArgumentParser) -> None:
    gen.add_argument("--env-description", required=True, metavar="FILE", help="the environment description (text)")
    gen.add_argument("--base-url", default=None, help="the OpenAI-compatible API root, e.g. http://localhost:8000/v1")
    gen.add_argument("--model", default=None, help="the model name the server knows")
    gen.add_argument("-o", "--output", default=None, metavar="OUT_DIR", help="folder for machine.rm, labeler.json")
    gen.add_argument(
        "--key",
        action="append",
        default=[],
        metavar="NAME[:SIZE][=TEXT]",
        help="an entry the labeler may read (SIZE for a vector, TEXT describes it; repeatable)",
    )
    gen.add_argument("--env", default=None, help="also offer the entries of this env's observation spec (nrt names)")
    gen.add_argument("--name", default=None, help="the environment's name in the questions (default: the file name)")
    gen.add_argument("--max-attempts", type=int, default=3, help="answers tried per question (default 3)")
    gen.add_argument("--dry-run", action="store_true", help="print the prompts and exit; calls nothing")
    gen.add_argument("--api-key-env", default="OPENAI_API_KEY", help="environment variable holding the API key")
    gen.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for one answer (default 120)")
    gen.add_argument("--max-retries", type=int, default=3, help="retries after HTTP 429/5xx (default 3)")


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


def _env_propositions(name: str) -> set[str]:
    """The propositions the labeler of env ``name`` produces (the env is built, then closed)."""
    from torchrl_nrt.envs import build

    built = build(name)
    built.env.close()
    return set(built.conditions)


def _refusal(err: Exception) -> str:
    """The one-line message of an error ``nrt`` reports."""
    if isinstance(err, FileNotFoundError):
        return f"no such file: {err.filename}"
    return str(err)


def _check(args: argparse.Namespace) -> int:
    try:
        rm = _load(args)
        produced = _env_propositions(args.env) if args.env else None
    except (NRTError, OSError) as err:
        if args.json:
            print(json.dumps({"error": _refusal(err), "line": getattr(err, "line", None)}))
        raise
    findings = rm.lint(propositions=produced)
    for finding in findings:
        print(f"{'error' if finding.error or args.strict else 'warning'}: {finding}", file=sys.stderr)
    info = summary(rm)
    if args.json:
        print(json.dumps({**info, "findings": [f.to_json() for f in findings]}))
    else:
        print(f"initial state:   {info['initial_state']}")
        print(f"states:          {info['states']}")
        print(f"terminal states: {info['terminal_states']}")
        print(f"propositions:    {info['propositions']}")
        print(f"edges:           {info['num_edges']}")
    return 1 if any(f.error or args.strict for f in findings) else 0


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

    source, target = _read(args.source), _read(args.target)
    found = match(source, target, approximate=args.approximate)
    if args.json:
        print(
            json.dumps(
                {**found.to_json(), "explanation": found.explain(source, target)} if args.explain else found.to_json()
            )
        )
        return 0
    print(f"kind:  {found.kind} (score {found.score})")
    for t, s in found.state_map.items():
        print(f"target state {t} -> {f'source state {s}' if s is not None else 'unmapped'}")
    for t, s in found.proposition_map.items():
        print(f"target proposition {t!r} -> {f'source proposition {s!r}' if s is not None else 'unmapped'}")
    if args.explain:
        print(*found.explain(source, target), sep="\n")
    return 0


def _translate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from torchrl_nrt.translation import SourceArtifact, match, translate

    artifact = SourceArtifact.load(args.source)
    target = _read(args.target)
    found = match(artifact.rm, target, approximate=args.approximate)
    options = {
        "gamma": args.gamma,
        "scale": args.scale,
        "shaping": args.shaping,
        "fraction": args.fraction,
        "failure": args.failure,
        "terminal_potential": args.terminal_potential,
    }
    table = translate(
        artifact.potentials, found, target, agent_gamma=args.agent_gamma, source_gamma=artifact.gamma, **options
    )
    out = Path(args.output)
    out.write_text(json.dumps({**table.to_json(target), "match": found.to_json()}, indent=2) + "\n", encoding="utf-8")
    print(f"{found.kind} match; wrote {out}")
    return 0


def _generate_task(args: argparse.Namespace) -> Task:
    from pathlib import Path

    from torchrl_nrt.generation import Task, entries_from_spec, parse_entry

    path = Path(args.env_description)
    entries = [parse_entry(text) for text in args.key]
    if args.env is not None:
        from torchrl_nrt.envs import make_env

        env = make_env(args.env, rm_transforms=False)
        try:
            named = {e.key for e in entries}
            entries += [
                e for e in entries_from_spec(env.observation_spec, batch_dims=len(env.batch_size)) if e.key not in named
            ]
        finally:
            env.close()
    if not entries:
        raise NRTError("nrt generate needs the entries the labeler may read: give --key NAME ... or --env ENV")
    return Task(args.name or path.stem, path.read_text(encoding="utf-8"), tuple(entries))


def _generate(args: argparse.Namespace) -> int:
    from torchrl_nrt.generation import (
        ChatClient,
        EndpointError,
        GenerationFailedError,
        format_prompts,
        generate,
        save_generated,
        save_transcript,
    )

    task = _generate_task(args)
    if args.dry_run:
        print(format_prompts(task), end="")
        return 0
    missing = [
        flag
        for flag, value in (("--base-url", args.base_url), ("--model", args.model), ("-o", args.output))
        if not value
    ]
    if missing:
        raise NRTError(f"nrt generate needs {', '.join(missing)} (or --dry-run)")
    client = ChatClient(
        args.base_url, args.model, api_key_env=args.api_key_env, timeout=args.timeout, max_retries=args.max_retries
    )
    meta = {"model": args.model, "base_url": args.base_url}
    try:
        result = generate(client, task, max_attempts=args.max_attempts)
    except (GenerationFailedError, EndpointError) as err:
        messages = getattr(err, "transcript", [])
        problems = getattr(err, "problems", ())
        path = save_transcript(args.output, task, messages, problems=problems, error=str(err), **meta)
        print(f"transcript: {path}", file=sys.stderr)
        raise
    files = save_generated(result, args.output, **meta)
    for problem in result.problems:
        print(f"retried: {problem.step}, attempt {problem.attempt}: {problem.problem}", file=sys.stderr)
    print(f"wrote {files.machine}")
    print(f"wrote {files.labeler}")
    print(f"transcript: {files.transcript}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``nrt`` with ``argv`` (default: the process arguments); returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        commands = {"check": _check, "draw": _draw, "match": _match, "translate": _translate, "generate": _generate}
        return commands[args.command](args)
    except (NRTError, OSError) as err:
        print(f"error: {_refusal(err)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
