"""Typed errors of :mod:`torchrl_nrt.generation`.

Every error derives from :class:`GenerationError`, itself an :class:`~torchrl_nrt.errors.NRTError`
(so a ``ValueError``). Endpoint problems are :class:`EndpointError`; an answer that cannot be used
is an :class:`AnswerError` (fed back to the model); running out of attempts is
:class:`GenerationFailedError`, which lists every attempt's problem.

Examples:
    >>> problems = [AttemptProblem("machine", 1, "bad line"), AttemptProblem("machine", 2, "no edge")]
    >>> err = GenerationFailedError("machine", problems)
    >>> print(err)
    no usable answer to the 'machine' question after 2 attempt(s):
      machine, attempt 1: bad line
      machine, attempt 2: no edge
    >>> isinstance(err, GenerationError) and isinstance(err, ValueError)
    True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from torchrl_nrt.errors import NRTError

__all__ = [
    "AnswerError",
    "AttemptProblem",
    "CodeInAnswerError",
    "EndpointError",
    "EndpointResponseError",
    "EndpointStatusError",
    "EndpointTimeoutError",
    "EndpointUnreachableError",
    "GeneratedFilesError",
    "GenerationError",
    "GenerationFailedError",
    "MissingDependencyError",
]


class GenerationError(NRTError):
    """Base class of the errors of reward-machine generation."""


class MissingDependencyError(GenerationError):
    """The optional ``openai`` client is not installed."""


class EndpointError(GenerationError):
    """The chat-completions endpoint could not give an answer."""


class EndpointUnreachableError(EndpointError):
    """Nothing answers at the base URL (connection refused, unknown host)."""


class EndpointTimeoutError(EndpointError):
    """The endpoint did not answer within the client's timeout."""


class EndpointStatusError(EndpointError):
    """The endpoint answered with an HTTP error status (after the retries, for 429 and 5xx).

    Attributes:
        status: the HTTP status code.
    """

    def __init__(self, message: str, *, status: int) -> None:
        self.status = status
        super().__init__(message)


class EndpointResponseError(EndpointError):
    """The endpoint answered, but not with a chat completion holding text."""


class AnswerError(GenerationError):
    """One answer of the model cannot be used; the message is what the model is told."""


class CodeInAnswerError(AnswerError):
    """The answer holds program code where a declarative spec was asked for (it is never run)."""


class GeneratedFilesError(GenerationError):
    """A generated ``machine.rm`` / ``labeler.json`` pair is missing, malformed or inconsistent."""


@dataclass(frozen=True)
class AttemptProblem:
    """Why one attempt at one question failed.

    Attributes:
        step: the question's name (``"propositions"``, ``"labeler"`` or ``"machine"``).
        attempt: 1-based attempt number within the step.
        problem: the error message the model was sent.
    """

    step: str
    attempt: int
    problem: str

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (as in the transcript)."""
        return {"step": self.step, "attempt": self.attempt, "problem": self.problem}


class GenerationFailedError(GenerationError):
    """No usable answer to one question within the attempt limit.

    Attributes:
        step: the question that failed.
        problems: every failed attempt of the generation, in order (earlier steps' retries included).
        transcript: the conversation so far (a list of chat messages), for saving.
    """

    def __init__(
        self, step: str, problems: Sequence[AttemptProblem], *, transcript: Sequence[dict[str, str]] = ()
    ) -> None:
        self.step = step
        self.problems = tuple(problems)
        self.transcript = list(transcript)
        failed = [p for p in self.problems if p.step == step]
        lines = "".join(f"\n  {p.step}, attempt {p.attempt}: {p.problem}" for p in failed)
        super().__init__(f"no usable answer to the {step!r} question after {len(failed)} attempt(s):{lines}")
