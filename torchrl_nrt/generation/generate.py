r"""The three-step conversation that generates a reward machine and its labeler (paper A.2.1, A.3).

:func:`generate` asks the questions of :data:`~torchrl_nrt.generation.prompts.STEPS` in turn:
(i) the propositions, (ii) the event function as a declarative labeler spec, (iii) the machine.
Each answer is read by :mod:`torchrl_nrt.generation.parse`; an unusable one is answered with the
problem (:func:`~torchrl_nrt.generation.prompts.feedback`) and the question is asked again, up to
``max_attempts`` times per question, after which
:class:`~torchrl_nrt.generation.errors.GenerationFailedError` lists every attempt's problem. Every
message, the failed answers included, stays in the conversation.

Examples:
    >>> from torchrl_nrt.generation.prompts import FEW_SHOT
    >>> class Scripted:  # answers with the worked example's own answers
    ...     def __init__(self, replies): self.replies = list(replies)
    ...     def complete(self, messages): return self.replies.pop(0)
    >>> replies = [FEW_SHOT.answers[s] for s in ("propositions", "labeler", "machine")]
    >>> result = generate(Scripted(replies), FEW_SHOT.task)
    >>> result.rm.propositions, result.rm.terminal_states
    (('a', 'c', 'e', 'f', 'g'), (5,))
    >>> result.labeler["c"]
    {'key': 'x_position', 'op': '>', 'value': 2}
    >>> bad = "Answer:\n```rm\n0\n[1]\n(0, 1, 'c' RewardControl())\n```"
    >>> generate(Scripted(replies[:2] + [bad, bad]), FEW_SHOT.task, max_attempts=2)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    torchrl_nrt.generation.errors.GenerationFailedError: no usable answer to the 'machine' question after 2 attempt(s):
      machine, attempt 1: the reward machine is malformed: machine:3: expected an edge ...
      machine, attempt 2: the reward machine is malformed: machine:3: expected an edge ...
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from torchrl_nrt.generation.client import Chat
from torchrl_nrt.generation.errors import (
    AnswerError,
    AttemptProblem,
    EndpointError,
    GenerationError,
    GenerationFailedError,
)
from torchrl_nrt.generation.parse import parse_labeler, parse_machine, parse_propositions
from torchrl_nrt.generation.prompts import FEW_SHOT, STEPS, Example, Task, feedback, initial_messages, question
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.transforms.conditions import Condition, condition_from_dict

__all__ = ["GenerationResult", "generate"]

Message = dict[str, str]


@dataclass
class GenerationResult:
    """What a generation produced.

    Attributes:
        task: the task asked about.
        propositions: proposition → meaning, from answer (i) (those the machine uses).
        labeler: proposition → condition (JSON form), one per machine proposition.
        rm: the machine, read from answer (iii).
        messages: the whole conversation, failed answers and feedback included.
        problems: every failed attempt, in order.
        dropped: propositions of answers (i)/(ii) that no edge uses (left out of the labeler).
    """

    task: Task
    propositions: dict[str, str]
    labeler: dict[str, dict[str, Any]]
    rm: RewardMachine
    messages: list[Message]
    problems: tuple[AttemptProblem, ...] = ()
    dropped: tuple[str, ...] = field(default_factory=tuple)

    @property
    def conditions(self) -> dict[str, Condition]:
        """The labeler as conditions, ready for :class:`~torchrl_nrt.transforms.LabelingTransform`."""
        return {p: condition_from_dict(c, where=f"proposition {p!r}") for p, c in self.labeler.items()}


class _Conversation:
    """The running conversation and its failed attempts."""

    def __init__(self, chat: Chat, task: Task, examples: Sequence[Example], max_attempts: int) -> None:
        self.chat = chat
        self.task = task
        self.max_attempts = max_attempts
        self.messages = initial_messages(task, examples=examples)
        self.problems: list[AttemptProblem] = []

    def ask(self, step: str, read: Callable[[str], Any]) -> Any:
        """Asks ``step`` (its question already last) until ``read`` accepts an answer."""
        for attempt in range(1, self.max_attempts + 1):
            try:
                reply = self.chat.complete(self.messages)
            except EndpointError as err:
                err.transcript = list(self.messages)  # type: ignore[attr-defined]
                raise
            self.messages.append({"role": "assistant", "content": reply})
            try:
                return read(reply)
            except AnswerError as err:
                self.problems.append(AttemptProblem(step, attempt, str(err)))
                if attempt == self.max_attempts:
                    raise GenerationFailedError(step, self.problems, transcript=self.messages) from None
                self.messages.append(feedback(step, self.task, str(err)))
        raise AssertionError("unreachable")  # pragma: no cover

    def next_question(self, step: str) -> None:
        self.messages.append({"role": "user", "content": question(step, self.task)})


def generate(
    chat: Chat, task: Task, *, max_attempts: int = 3, examples: Sequence[Example] = (FEW_SHOT,)
) -> GenerationResult:
    """Generates a reward machine and its labeler for ``task`` by the three-question conversation.

    Args:
        chat: the model (a :class:`~torchrl_nrt.generation.client.ChatClient` or any :class:`Chat`).
        task: the environment's name, description and readable entries.
        max_attempts: answers tried per question before giving up.
        examples: the worked examples put before the task (default: the paper's HalfCheetah).

    Raises:
        GenerationFailedError: a question got no usable answer in ``max_attempts`` tries.
        EndpointError: the endpoint failed (it carries ``transcript``, the conversation so far).
    """
    if max_attempts < 1:
        raise GenerationError(f"max_attempts must be at least 1, got {max_attempts!r}")
    talk = _Conversation(chat, task, examples, max_attempts)
    props = talk.ask(STEPS[0], parse_propositions)
    talk.next_question(STEPS[1])
    labeler = talk.ask(STEPS[1], lambda reply: parse_labeler(reply, list(props), task.entries))
    talk.next_question(STEPS[2])
    rm = talk.ask(STEPS[2], lambda reply: parse_machine(reply, list(labeler)))
    used = set(rm.propositions)
    return GenerationResult(
        task=task,
        propositions={p: m for p, m in props.items() if p in used},
        labeler={p: c for p, c in labeler.items() if p in used},
        rm=rm,
        messages=talk.messages,
        problems=tuple(talk.problems),
        dropped=tuple(p for p in labeler if p not in used),
    )
