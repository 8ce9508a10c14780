"""A client for any OpenAI-compatible chat-completions endpoint (hosted APIs, vLLM, Ollama, llama.cpp).

:class:`ChatClient` wraps the ``openai`` package (an optional dependency, imported when a client is
made) pointed at ``base_url``. The API key is read from an environment variable
(``OPENAI_API_KEY`` unless told otherwise); when it is unset a placeholder is sent, which local
servers accept. Requests time out after ``timeout`` seconds.

Retries: an answer with status 429 or 5xx is retried up to ``max_retries`` times, waiting
``backoff * 2**i`` seconds before retry ``i`` (or the server's ``Retry-After``, at most
``max_backoff``). Other statuses, an unreachable endpoint and a timeout are not retried: they raise
at once, as :class:`~torchrl_nrt.generation.errors.EndpointStatusError`,
:class:`~torchrl_nrt.generation.errors.EndpointUnreachableError` and
:class:`~torchrl_nrt.generation.errors.EndpointTimeoutError`. (The ``openai`` client's own retries
are switched off, so these are the only ones.)

Anything with a ``complete(messages) -> str`` method is a :class:`Chat` and can stand in for the
client (a scripted one for tests and examples).

Examples:
    >>> client = ChatClient("http://127.0.0.1:8000/v1", "qwen2.5-7b-instruct", timeout=30)  # doctest: +SKIP
    >>> client.complete([{"role": "user", "content": "Say hi."}])  # doctest: +SKIP
    'Hi!'
    >>> backoff_delays(3, backoff=0.5)
    [0.5, 1.0, 2.0]
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

from torchrl_nrt.generation.errors import (
    EndpointResponseError,
    EndpointStatusError,
    EndpointTimeoutError,
    EndpointUnreachableError,
    GenerationError,
    MissingDependencyError,
)

__all__ = [
    "DEFAULT_API_KEY_ENV",
    "PLACEHOLDER_API_KEY",
    "RETRY_STATUSES",
    "Chat",
    "ChatClient",
    "backoff_delays",
]

DEFAULT_API_KEY_ENV = "OPENAI_API_KEY"
#: sent when the key's environment variable is unset; vLLM, Ollama and llama.cpp ignore it
PLACEHOLDER_API_KEY = "no-key"
#: statuses that are retried with backoff
RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})

Message = dict[str, str]


@runtime_checkable
class Chat(Protocol):
    """Something that answers a conversation with the assistant's next message."""

    def complete(self, messages: Sequence[Message]) -> str:
        """The assistant's reply to ``messages`` (OpenAI chat messages)."""
        ...


def backoff_delays(retries: int, *, backoff: float = 1.0, max_backoff: float = 30.0) -> list[float]:
    """The waits before each retry: ``backoff * 2**i``, capped at ``max_backoff``."""
    return [min(backoff * 2**i, max_backoff) for i in range(retries)]


def _openai() -> Any:
    try:
        import openai
    except ImportError:  # pragma: no cover - depends on the install
        raise MissingDependencyError(
            "reward-machine generation needs the 'openai' package: pip install openai"
        ) from None
    return openai


def _retry_after(err: Any) -> float | None:
    headers = getattr(getattr(err, "response", None), "headers", None) or {}
    value = headers.get("retry-after")
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None


def _body(err: Any, limit: int = 300) -> str:
    response = getattr(err, "response", None)
    text = getattr(response, "text", "") or str(getattr(err, "message", "")) or str(err)
    return text if len(text) <= limit else text[:limit] + "..."


class ChatClient:
    """Chat completions from an OpenAI-compatible endpoint.

    Args:
        base_url: the API root, ending in ``/v1`` (e.g. ``http://localhost:8000/v1`` for vLLM,
            ``http://localhost:11434/v1`` for Ollama).
        model: the model name the server knows.

    Keyword Args:
        api_key_env: the environment variable holding the API key.
        timeout: seconds to wait for one answer.
        max_retries: retries after a 429 or 5xx answer.
        backoff: the first retry's wait in seconds (doubled each retry).
        max_backoff: the longest wait.
        temperature: sampling temperature (``None``: the server's default).
        max_tokens: the longest answer (``None``: the server's default).
        sleep: the wait function (tests pass a recorder).

    Raises:
        MissingDependencyError: ``openai`` is not installed.
    """

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key_env: str = DEFAULT_API_KEY_ENV,
        timeout: float = 120.0,
        max_retries: int = 3,
        backoff: float = 1.0,
        max_backoff: float = 30.0,
        temperature: float | None = 0.0,
        max_tokens: int | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if timeout <= 0 or max_retries < 0 or backoff < 0:
            raise GenerationError(
                f"timeout must be positive and max_retries, backoff non-negative; got timeout={timeout!r}, "
                f"max_retries={max_retries!r}, backoff={backoff!r}"
            )
        openai = _openai()
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.api_key_env = api_key_env
        self.timeout = float(timeout)
        self.max_retries = int(max_retries)
        self.backoff = float(backoff)
        self.max_backoff = float(max_backoff)
        self.temperature = temperature
        self.max_tokens = max_tokens
        self._sleep = sleep
        self._errors = openai
        key = os.environ.get(api_key_env) or PLACEHOLDER_API_KEY
        self._client = openai.OpenAI(base_url=self.base_url, api_key=key, timeout=self.timeout, max_retries=0)

    def __repr__(self) -> str:
        return f"ChatClient(base_url={self.base_url!r}, model={self.model!r}, timeout={self.timeout!r})"

    def _request(self, messages: Sequence[Message]) -> Any:
        options: dict[str, Any] = {}
        if self.temperature is not None:
            options["temperature"] = self.temperature
        if self.max_tokens is not None:
            options["max_tokens"] = self.max_tokens
        return self._client.chat.completions.create(model=self.model, messages=list(messages), **options)

    def complete(self, messages: Sequence[Message]) -> str:
        """The assistant's reply to ``messages``.

        Raises:
            EndpointUnreachableError: nothing answers at ``base_url``.
            EndpointTimeoutError: no answer within ``timeout`` seconds.
            EndpointStatusError: an HTTP error status (429/5xx after ``max_retries`` retries).
            EndpointResponseError: the answer holds no message text.
        """
        delays = backoff_delays(self.max_retries, backoff=self.backoff, max_backoff=self.max_backoff)
        for attempt in range(self.max_retries + 1):
            try:
                response = self._request(messages)
            except self._errors.APITimeoutError:
                raise EndpointTimeoutError(
                    f"the endpoint {self.base_url!r} did not answer within {self.timeout!r} s "
                    f"(model {self.model!r}); raise the timeout or check the server"
                ) from None
            except self._errors.APIConnectionError as err:
                raise EndpointUnreachableError(
                    f"cannot reach the endpoint {self.base_url!r} ({err.__cause__ or err}); "
                    f"is the server running, and does the URL end in '/v1'?"
                ) from None
            except self._errors.APIStatusError as err:
                if err.status_code in RETRY_STATUSES and attempt < self.max_retries:
                    wait = _retry_after(err)
                    self._sleep(min(wait, self.max_backoff) if wait is not None else delays[attempt])
                    continue
                raise self._status_error(err, attempt) from None
            except self._errors.APIError as err:  # e.g. a body that is not a chat completion
                raise EndpointResponseError(f"the endpoint {self.base_url!r} gave an unusable answer: {err}") from None
            return self._text(response)
        raise AssertionError("unreachable")  # pragma: no cover

    def _status_error(self, err: Any, attempt: int) -> EndpointStatusError:
        status = int(err.status_code)
        hint = ""
        if status in (401, 403):
            hint = f"; set the API key in the environment variable {self.api_key_env!r}"
        elif status == 404:
            hint = f"; check the base URL (it usually ends in '/v1') and the model name {self.model!r}"
        tries = f" after {attempt + 1} attempt(s)" if status in RETRY_STATUSES else ""
        return EndpointStatusError(
            f"the endpoint {self.base_url!r} answered HTTP {status}{tries}: {_body(err)!r}{hint}", status=status
        )

    def _text(self, response: Any) -> str:
        choices = getattr(response, "choices", None) or []
        content = choices[0].message.content if choices and getattr(choices[0], "message", None) else None
        if not isinstance(content, str) or not content.strip():
            raise EndpointResponseError(
                f"the endpoint {self.base_url!r} answered without message text: {str(response)[:300]!r}"
            )
        return content
