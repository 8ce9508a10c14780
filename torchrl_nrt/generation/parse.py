r"""Reading the model's answers: untrusted text in, checked data out.

Nothing here runs, imports or evaluates what the model wrote. JSON is read with :func:`json.loads`,
the machine with the reward-machine parser (:meth:`~torchrl_nrt.RewardMachine.from_text`), and
the labeler with :func:`~torchrl_nrt.transforms.condition_from_dict`. An answer that holds program
code where data was asked for is rejected with :class:`~torchrl_nrt.generation.errors.CodeInAnswerError`.

Each ``parse_*`` function raises :class:`~torchrl_nrt.generation.errors.AnswerError` with a message
meant for the model, which is sent back to it on a retry.

Examples:
    >>> answer = 'Think: two checkpoints.\nAnswer:\n```json\n{"a": "past x = 1", "b": "past x = 2"}\n```'
    >>> parse_propositions(answer)
    {'a': 'past x = 1', 'b': 'past x = 2'}
    >>> parse_labeler('```json\n{"a": {"key": "x", "op": ">", "value": 1}}\n```', ["a"], [Entry("x")])
    {'a': {'key': 'x', 'op': '>', 'value': 1}}
    >>> parse_labeler("```python\nimport os\n```", ["a"], [Entry("x")])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    torchrl_nrt.generation.errors.CodeInAnswerError: the answer holds program code (a ```python block); ... never run
    >>> text = "0\n[1]\n(0, 0, '!a', RewardControl())\n(0, 1, 'a', ConstantRewardFunction(1))"
    >>> rm = parse_machine(f"```rm\n{text}\n```", ["a"])
    >>> rm.states, rm.propositions
    ((0, 1), ('a',))
"""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

from torchrl_nrt.errors import NRTError
from torchrl_nrt.generation.entries import Entry, check_condition_keys
from torchrl_nrt.generation.errors import AnswerError, CodeInAnswerError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms.conditions import condition_from_dict

__all__ = [
    "Block",
    "answer_part",
    "check_no_code",
    "code_like",
    "fenced_blocks",
    "parse_labeler",
    "parse_machine",
    "parse_propositions",
    "unreachable_states",
]

_ANSWER = re.compile(r"answer\s*\**\s*:", re.IGNORECASE)
_FENCE = re.compile(r"```[ \t]*([\w+.-]*)[^\n]*\n(.*?)```", re.DOTALL)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_RESERVED = {"True", "False"}
_CODE_LANGS = {
    "python", "py", "python3", "ipython", "javascript", "js", "typescript", "ts", "bash", "sh", "shell",
    "zsh", "powershell", "ps1", "c", "cpp", "c++", "java", "ruby", "rb", "perl", "php", "lua", "r", "go", "rust",
}  # fmt: skip
_CODE_LINE = re.compile(
    r"""^\s*(?:import\s+[\w.]+|from\s+[\w.]+\s+import\b|def\s+\w+\s*\(|class\s+\w+\s*[(:]|async\s+def\b|
        lambda\b[^:]*:|return\b|if\s.*:\s*$|for\s.*\bin\b.*:\s*$|while\s.*:\s*$|with\s.*:\s*$)""",
    re.VERBOSE | re.MULTILINE,
)
_CODE_CALL = re.compile(
    r"__\w+__|\b(?:exec|eval|compile|open|getattr|setattr|system|popen)\s*\(|\bos\.\w+|\bsubprocess\b"
)


@dataclass(frozen=True)
class Block:
    """A fenced block of an answer: its language tag (lower case, may be empty) and its text."""

    lang: str
    body: str


def answer_part(text: str) -> str:
    r"""The text after the last ``Answer:`` (the whole text when there is none).

    Examples:
        >>> answer_part("Think: x.\nAnswer: 42")
        ' 42'
    """
    found = list(_ANSWER.finditer(text))
    return text[found[-1].end() :] if found else text


def fenced_blocks(text: str) -> list[Block]:
    r"""Every fenced block of ``text``, in order.

    Examples:
        >>> fenced_blocks("a\n```json\n[1]\n```\nb\n```\nx\n```")
        [Block(lang='json', body='[1]\n'), Block(lang='', body='x\n')]
    """
    return [Block(m.group(1).lower(), m.group(2)) for m in _FENCE.finditer(text)]


def code_like(text: str) -> str | None:
    r"""The first line of ``text`` that reads like a program statement, or ``None``.

    Examples:
        >>> code_like("(0, 1, 'a', RewardControl())"), code_like("x = 1\nimport os")
        (None, 'import os')
    """
    for pattern in (_CODE_LINE, _CODE_CALL):
        found = pattern.search(text)
        if found is not None:
            head = text[: found.start()]
            line_start = head.rfind("\n") + 1
            line_end = text.find("\n", found.end())
            return text[line_start : line_end if line_end >= 0 else len(text)].strip()
    return None


def check_no_code(text: str, *, what: str) -> None:
    """Rejects an answer with a fenced block tagged as program code (```python, ```bash...).

    The answer is only ever read, never run; this makes the model's mistake explicit.

    Raises:
        CodeInAnswerError: naming the block's language and what ``what`` must be instead.
    """
    for block in fenced_blocks(text):
        if block.lang in _CODE_LANGS:
            raise CodeInAnswerError(f"the answer holds program code (a ```{block.lang} block); {_rule(what)}")


def _rule(what: str) -> str:
    return f"{what}: answers are read as data and never run"


def _unreadable(body: str, what: str, problem: str) -> AnswerError:
    """The error for a payload that does not parse: :class:`CodeInAnswerError` when it reads like code."""
    line = code_like(body)
    if line is not None:
        return CodeInAnswerError(f"the answer holds program code ({line!r}); {_rule(what)}")
    return AnswerError(problem)


def _payload(text: str, *, prefer: Collection[str], avoid: Collection[str] = ()) -> str:
    """The answer's data: its last block tagged ``prefer``, else its last other block, else the answer part."""
    part = answer_part(text)
    blocks = fenced_blocks(part) or fenced_blocks(text)
    tagged = [b for b in blocks if b.lang in prefer]
    if tagged:
        return tagged[-1].body
    others = [b for b in blocks if b.lang not in avoid]
    if others:
        return others[-1].body
    return part


def _json(text: str, what: str, rule: str) -> Any:
    check_no_code(text, what=rule)
    body = _payload(text, prefer={"json", "jsonc", "json5"}).strip()
    if not body.startswith(("{", "[")):
        start = min((i for i in (body.find("{"), body.find("[")) if i >= 0), default=-1)
        body = body[start:] if start >= 0 else body
    try:
        return json.loads(body)
    except json.JSONDecodeError as err:
        problem = (
            f"{what} is not valid JSON ({err.msg} at line {err.lineno}, column {err.colno}); "
            f"write one ```json block holding only the JSON (no comments, no trailing commas)"
        )
        raise _unreadable(body, rule, problem) from None


def parse_propositions(text: str) -> dict[str, str]:
    """The propositions of the answer to question (i): name → meaning.

    Takes a JSON object (name → meaning) or a list of names. A negated name (``"!c"``) is dropped when
    ``"c"`` is listed too.

    Raises:
        CodeInAnswerError: the answer holds code.
        AnswerError: not JSON, no propositions, a bad or repeated name.
    """
    data = _json(text, "the propositions answer", "the propositions must be a JSON object")
    if isinstance(data, dict):
        items = [(k, v if isinstance(v, str) else json.dumps(v)) for k, v in data.items()]
    elif isinstance(data, list) and all(isinstance(x, str) for x in data):
        items = [(x, "") for x in data]
    else:
        raise AnswerError(f"the propositions must be a JSON object (name -> meaning), got {data!r}")
    names = {k for k, _ in items}
    out: dict[str, str] = {}
    for name, meaning in items:
        if name.startswith("!") and name[1:] in names:
            continue
        if not _NAME.match(name) or name in _RESERVED:
            raise AnswerError(
                f"proposition name {name!r} is not allowed: use letters, digits and '_', starting with a letter "
                f"(not 'True'/'False', no negation '!')"
            )
        out[name] = meaning
    if not out:
        raise AnswerError("the answer lists no proposition")
    return out


def parse_labeler(text: str, propositions: Sequence[str], entries: Sequence[Entry]) -> dict[str, dict[str, Any]]:
    """The labeler spec of the answer to question (ii): proposition → condition (JSON form).

    Raises:
        CodeInAnswerError: the answer holds code (e.g. the paper's Python ``get_events``).
        AnswerError: not a JSON object, a proposition missing or unknown, a malformed condition, or a
            condition reading an entry that is not available.
    """
    data = _json(text, "the event function", "the event function must be the JSON labeler spec")
    if not isinstance(data, dict):
        raise AnswerError(f"the event function must be a JSON object (proposition -> condition), got {data!r}")
    unknown = [p for p in data if p not in propositions]
    if unknown:
        raise AnswerError(
            f"the event function defines {unknown!r}, which are not propositions; propositions: {list(propositions)!r}"
        )
    missing = [p for p in propositions if p not in data]
    if missing:
        raise AnswerError(
            f"the event function has no condition for proposition(s) {missing!r}; every proposition needs one"
        )
    out = {}
    for prop in propositions:
        where = f"proposition {prop!r}"
        try:
            cond = condition_from_dict(data[prop], where=where)
        except NRTError as err:
            raise AnswerError(str(err)) from None
        check_condition_keys(cond, entries, where=where)
        out[prop] = cond.to_dict()
    return out


def unreachable_states(rm: RewardMachine) -> list[int]:
    """States no path of edges reaches from the initial state."""
    seen, todo = {rm.initial_state}, [rm.initial_state]
    while todo:
        u = todo.pop()
        for edge in rm.edges:
            if edge.source == u and edge.target not in seen:
                seen.add(edge.target)
                todo.append(edge.target)
    return [s for s in rm.states if s not in seen]


def parse_machine(text: str, propositions: Sequence[str], *, source: str = "machine") -> RewardMachine:
    """The reward machine of the answer to question (iii), checked.

    Checks: the text parses (errors name the line of the machine text), the edges leaving each state
    are deterministic (no overlap), every formula uses only ``propositions``, and every state is
    reachable from the initial state.

    Raises:
        CodeInAnswerError: the answer holds code.
        AnswerError: any failed check.
    """
    rule = "the reward machine must be the machine text"
    check_no_code(text, what=rule)
    body = _payload(text, prefer={"rm", "text", "txt", "plain", "plaintext"}, avoid={"json"})
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # overlaps raise with strict=True; nothing else should warn
            rm = RewardMachine.from_text(body, source=source, strict=True)
    except NRTError as err:
        raise _unreadable(body, rule, f"the reward machine is malformed: {err}") from None
    extra = [p for p in rm.propositions if p not in propositions]
    if extra:
        raise AnswerError(
            f"the machine's formulas use proposition(s) {extra!r} that the event function does not define; "
            f"defined: {list(propositions)!r}"
        )
    if not rm.edges:
        raise AnswerError("the reward machine has no edge")
    lost = unreachable_states(rm)
    if lost:
        raise AnswerError(f"state(s) {lost!r} cannot be reached from the initial state {rm.initial_state!r}")
    return rm
