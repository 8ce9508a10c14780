"""Reward-machine generation with a language model (the paper's RM generator, appendix A.1-A.3).

A model behind any OpenAI-compatible chat-completions endpoint answers three questions about an
environment description: (i) the propositions, (ii) the event function, as a declarative labeler
spec (JSON), (iii) the machine. Answers are untrusted data: they are parsed and checked, never run,
and an unusable answer is sent back with the problem for another try.

* :mod:`~torchrl_nrt.generation.prompts`: the conversation (RM definition, formats, the few-shot
  HalfCheetah example, the questions);
* :mod:`~torchrl_nrt.generation.client`: :class:`ChatClient`, timeouts and retries;
* :mod:`~torchrl_nrt.generation.parse`: reading and checking each answer;
* :mod:`~torchrl_nrt.generation.generate`: :func:`generate`, the conversation with retries;
* :mod:`~torchrl_nrt.generation.files`: ``machine.rm`` + ``labeler.json`` + ``transcript.json``;
* :mod:`~torchrl_nrt.generation.attach`: a generated machine on an env, in place of a shipped one.

See ``docs/generation.md``; ``nrt generate`` runs it from the command line.

Examples:
    >>> task = Task("Corridor", "Walk right past x = 1 to the exit at x = 3.", [Entry("x")])
    >>> print(format_prompts(task).splitlines()[0])
    === system ===
"""

from __future__ import annotations

from torchrl_nrt.generation.attach import attach_machine, make_env_generated
from torchrl_nrt.generation.client import Chat, ChatClient
from torchrl_nrt.generation.entries import Entry, entries_from_spec, parse_entry
from torchrl_nrt.generation.errors import (
    AnswerError,
    AttemptProblem,
    CodeInAnswerError,
    EndpointError,
    EndpointResponseError,
    EndpointStatusError,
    EndpointTimeoutError,
    EndpointUnreachableError,
    GeneratedFilesError,
    GenerationError,
    GenerationFailedError,
    MissingDependencyError,
)
from torchrl_nrt.generation.files import GeneratedFiles, load_generated, save_generated, save_transcript
from torchrl_nrt.generation.generate import GenerationResult, generate
from torchrl_nrt.generation.prompts import FEW_SHOT, STEPS, Example, Task, format_prompts, initial_messages

__all__ = [
    "FEW_SHOT",
    "STEPS",
    "AnswerError",
    "AttemptProblem",
    "Chat",
    "ChatClient",
    "CodeInAnswerError",
    "EndpointError",
    "EndpointResponseError",
    "EndpointStatusError",
    "EndpointTimeoutError",
    "EndpointUnreachableError",
    "Entry",
    "Example",
    "GeneratedFiles",
    "GeneratedFilesError",
    "GenerationError",
    "GenerationFailedError",
    "GenerationResult",
    "MissingDependencyError",
    "Task",
    "attach_machine",
    "entries_from_spec",
    "format_prompts",
    "generate",
    "initial_messages",
    "load_generated",
    "make_env_generated",
    "parse_entry",
    "save_generated",
    "save_transcript",
]
