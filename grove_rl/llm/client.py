"""The LLM reward writer: asks an OpenAI-compatible server for ``compute_reward`` code.

``RewardWriter(LLMConfig.from_env()).generate("raise both arms", "humanoid15")`` builds the
prompt (``grove_rl.llm.prompt``), asks the chat-completions API of OpenAI, vLLM, Ollama or a
llama.cpp server, extracts the code from the answer and caches it on disk
(``grove_rl.llm.cache``); a cache hit makes no request (unless it is the very code a correction is
about). Each request has one total deadline (``timeout_s``: connecting, the headers and every
read of the body, which is read in chunks and cut at the deadline or past ``MAX_RESPONSE_BYTES``).
Time-outs, connection failures, 429 and
5xx answers and malformed answers (empty, no code, more than one ``compute_reward``, cut off at
the token limit) are retried with exponential back-off; after the last attempt one
:class:`LLMError` gives every attempt's reason. Other HTTP errors (a bad key, an unknown model)
fail at once.

The code comes back as text: it is untrusted, and only ``grove_rl.llm.sandbox`` may run it.
``load_reward_code(path)`` reads a reward written by hand or saved from a run the same way
(``grove train --reward-code FILE``), with no LLM.
"""

from __future__ import annotations

import ast
import json
import logging
import os
import re
import textwrap
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import openai

from grove_rl.llm.api import FUNCTION_NAME
from grove_rl.llm.cache import CacheKey, RewardCodeCache, default_cache_dir, prompt_hash
from grove_rl.llm.prompt import build_messages

log = logging.getLogger(__name__)

#: Environment variables read by :meth:`LLMConfig.from_env`.
ENV_MODEL, ENV_BASE_URL, ENV_API_KEY = "GROVE_LLM_MODEL", "OPENAI_BASE_URL", "OPENAI_API_KEY"

#: The key sent when a local server (base URL given) needs none; such servers accept any.
NO_KEY = "no-key"

#: Longest response body read from the server.
MAX_RESPONSE_BYTES = 8 << 20

_THINK = re.compile(r"<think>.*?</think>", re.DOTALL | re.IGNORECASE)
_DEF = re.compile(rf"^[ \t]*def[ \t]+{FUNCTION_NAME}[ \t]*\(", re.MULTILINE)


class LLMError(RuntimeError):
    """The LLM gave no usable reward code.

    Attributes:
        attempts: the reason each attempt failed, in order.
    """

    def __init__(self, message: str, attempts: list[str]) -> None:
        self.attempts = list(attempts)
        listed = "; ".join(f"attempt {i}: {reason}" for i, reason in enumerate(self.attempts, 1))
        super().__init__(f"{message} ({listed})" if listed else message)


class CodeExtractionError(ValueError):
    """An answer or file that holds no single ``compute_reward`` definition."""


def extract_code(text: str) -> str:
    """The reward code in an LLM answer: the ```python block that defines ``compute_reward``.

    Reasoning (``<think>...</think>``) is dropped first. Without fences, an answer that parses as
    Python is code as a whole; otherwise the bare ``def compute_reward`` and its indented body.
    The code is returned unchanged (a fenced block dedented, blank space around it trimmed):
    judging it is the sandbox's job.

    Raises:
        CodeExtractionError: empty text, no ``compute_reward``, several blocks defining it, or
            one block defining it more than once.
    """
    text = _THINK.sub("", text or "").strip()
    if not text:
        raise CodeExtractionError("empty answer")
    blocks = _fenced_blocks(text)
    if blocks:
        defining = [b for b in blocks if _DEF.search(b)]
        if not defining:
            raise CodeExtractionError(f"no code block defines {FUNCTION_NAME} ({len(blocks)} code blocks)")
        if len(defining) > 1:
            raise CodeExtractionError(f"{len(defining)} code blocks define {FUNCTION_NAME}; expected one")
        code = defining[0]
    else:
        code = _bare_code(text)
    count = len(_DEF.findall(code))
    if count != 1:
        raise CodeExtractionError(f"{FUNCTION_NAME} is defined {count} times; expected once")
    return code.strip("\n").rstrip() + "\n"


def _fenced_blocks(text: str) -> list[str]:
    """The contents of the Markdown code fences (lines opening with three backticks) in ``text``, dedented."""
    blocks, current = [], None
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            if current is None:
                current = []
            else:
                blocks.append(textwrap.dedent("\n".join(current)))
                current = None
        elif current is not None:
            current.append(line)
    if current is not None:  # an unclosed fence runs to the end of the answer
        blocks.append(textwrap.dedent("\n".join(current)))
    return blocks


def _bare_code(text: str) -> str:
    """Code given without fences: all of ``text`` if it parses, else the bare def and its body."""
    try:
        ast.parse(text)  # parsing runs nothing
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        pass
    else:
        return text
    match = _DEF.search(text)
    if match is None:
        raise CodeExtractionError(f"no code block and no definition of {FUNCTION_NAME} in the answer")
    lines = text[match.start():].splitlines()
    end = 1
    while end < len(lines) and (not lines[end].strip() or lines[end][:1].isspace()):
        end += 1
    return "\n".join(lines[:end])


def load_reward_code(path: str | os.PathLike) -> str:
    """Reward code from a file (a ``.py`` file, or a saved LLM answer), extracted as answers are.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not UTF-8 text or holds no single ``compute_reward``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such reward-code file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: expected UTF-8 text with {FUNCTION_NAME}, found undecodable bytes ({err})") from None
    try:
        return extract_code(text)
    except CodeExtractionError as err:
        raise ValueError(f"{path}: expected one definition of {FUNCTION_NAME}: {err}") from None


@dataclass(frozen=True)
class LLMConfig:
    """Which server and model write the reward, and how patiently to ask."""

    model: str
    """Model name as the server knows it (``gpt-4o``, ``Qwen/Qwen2.5-Coder-32B-Instruct``, ``llama3.1``)."""
    base_url: str | None = None
    """OpenAI-compatible API root, e.g. ``http://localhost:11434/v1`` (Ollama); ``None``: OpenAI's."""
    api_key: str | None = field(default=None, repr=False)
    """API key; ``None`` with a ``base_url`` sends a placeholder (local servers need none)."""
    temperature: float = 0.7
    """Sampling temperature, 0 to 2."""
    samples: int = 1
    """Answers asked for per request (the API's ``n``); every one that holds code is a candidate."""
    max_tokens: int | None = None
    """Upper bound on each answer's length in tokens; ``None``: the server's."""
    timeout_s: float = 120.0
    """Seconds one request may take in all (connect, headers, the whole body) before it counts as timed out."""
    max_attempts: int = 4
    """Requests tried before :class:`LLMError`."""
    backoff_s: float = 2.0
    """Wait before the second attempt; it doubles after each failed attempt."""
    max_backoff_s: float = 60.0
    """Longest wait between attempts."""
    cache_dir: Path | None = field(default_factory=default_cache_dir)
    """Directory of cached answers; ``None``: no cache."""

    def __post_init__(self) -> None:
        checks = [
            ("model", bool(self.model and self.model.strip()), "a model name"),
            ("temperature", 0.0 <= self.temperature <= 2.0, "a number in [0, 2]"),
            ("samples", 1 <= self.samples <= 16, "an integer in [1, 16]"),
            ("max_tokens", self.max_tokens is None or self.max_tokens >= 1, "a positive integer or None"),
            ("timeout_s", self.timeout_s > 0, "a positive number of seconds"),
            ("max_attempts", 1 <= self.max_attempts <= 20, "an integer in [1, 20]"),
            ("backoff_s", self.backoff_s >= 0, "a non-negative number of seconds"),
            ("max_backoff_s", self.max_backoff_s >= self.backoff_s, "at least backoff_s"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ValueError(f"LLM config {name}: expected {expected}, found {getattr(self, name)!r}")
        if self.api_key is None and self.base_url is None:
            raise ValueError(f"LLM config api_key: expected a key for OpenAI's API (set {ENV_API_KEY}), "
                             f"or a base_url of a local server (set {ENV_BASE_URL}); found neither")

    @classmethod
    def from_env(cls, **overrides: object) -> LLMConfig:
        """A config from ``GROVE_LLM_MODEL``, ``OPENAI_BASE_URL`` and ``OPENAI_API_KEY``; ``overrides`` win.

        An override of ``None`` counts as not given (so unset command-line flags can be passed
        through); to turn the cache off, ``dataclasses.replace(config, cache_dir=None)``.

        Raises:
            ValueError: no model named (neither ``model=`` nor ``GROVE_LLM_MODEL``), or a bad value.
        """
        values: dict[str, object] = {"model": os.environ.get(ENV_MODEL, ""),
                                     "base_url": os.environ.get(ENV_BASE_URL) or None,
                                     "api_key": os.environ.get(ENV_API_KEY) or None}
        values.update({k: v for k, v in overrides.items() if v is not None})
        if not values["model"]:
            raise ValueError(f"LLM config model: expected a model name (set {ENV_MODEL}), found none")
        return cls(**values)


class RewardWriter:
    """Writes ``compute_reward`` code for an instruction with an LLM (see the module docstring)."""

    def __init__(self, config: LLMConfig) -> None:
        self.config = config
        self.cache = None if config.cache_dir is None else RewardCodeCache(config.cache_dir)
        self._client = openai.OpenAI(api_key=config.api_key or NO_KEY, base_url=config.base_url,
                                     timeout=config.timeout_s, max_retries=0)
        self.last_retries: list[str] = []
        """The reasons of the attempts the last request retried before it succeeded (for the run's events)."""

    def generate(self, instruction: str, embodiment: str, feedback: str | None = None,
                 previous_code: str | None = None, *, max_episode_steps: int | None = None) -> str:
        """The first candidate of :meth:`candidates`: one reward code as text."""
        return self.candidates(instruction, embodiment, feedback, previous_code,
                               max_episode_steps=max_episode_steps)[0]

    def candidates(self, instruction: str, embodiment: str, feedback: str | None = None,
                   previous_code: str | None = None, *, max_episode_steps: int | None = None) -> list[str]:
        """Reward codes for ``instruction`` on ``embodiment``, one per usable answer (``samples``).

        ``feedback`` (and the ``previous_code`` it is about) asks for a corrected version; see
        ``grove_rl.llm.prompt.build_messages``. Answers come from the cache when the same
        request was answered before.

        Raises:
            LLMError: no usable answer after ``max_attempts``, or an error not worth retrying.
        """
        messages = build_messages(embodiment, instruction, feedback, previous_code,
                                  max_episode_steps=max_episode_steps)
        key = CacheKey(instruction=instruction, embodiment=embodiment, model=self.config.model,
                       prompt_hash=prompt_hash(messages), samples=self.config.samples,
                       temperature=self.config.temperature)
        self.last_retries = []
        if self.cache is not None:
            cached = self.cache.get(key)
            if cached is not None and previous_code not in cached:  # a correction never gets the code it corrects
                log.info("reward code from the cache: %s", self.cache.path(key))
                return cached
        codes, answers = self._ask(messages)
        if self.cache is not None:
            self.cache.put(key, codes, answers)
        return codes

    def _ask(self, messages: list[dict[str, str]]) -> tuple[list[str], list[str]]:
        """The usable codes and their answers for ``messages``, retrying as the module says."""
        cfg = self.config
        extra: dict[str, object] = {}
        if cfg.samples > 1:
            extra["n"] = cfg.samples
        if cfg.max_tokens is not None:
            extra["max_tokens"] = cfg.max_tokens
        reasons: list[str] = []
        for attempt in range(cfg.max_attempts):
            if attempt:
                wait = min(cfg.backoff_s * 2 ** (attempt - 1), cfg.max_backoff_s)
                log.warning("LLM attempt %d failed (%s); retrying in %.2g s", attempt, reasons[-1], wait)
                time.sleep(wait)
            try:
                body = self._request(messages, extra)
            except (openai.APITimeoutError, TimeoutError):
                reasons.append(f"timed out after {cfg.timeout_s:g} s (the whole request)")
                continue
            except openai.APIConnectionError as err:
                reasons.append(f"cannot reach {self._client.base_url}: {err}")
                continue
            except (openai.InternalServerError, openai.RateLimitError) as err:
                reasons.append(err.message)
                continue
            except openai.APIStatusError as err:
                reasons.append(err.message)
                raise LLMError(f"the LLM server refused the request (model {cfg.model!r}); not retried",
                               reasons) from None
            try:
                choices = _choices(body)
            except ValueError as err:
                reasons.append(f"malformed response: {err}")
                continue
            codes, answers, problems = [], [], []
            for content, finish_reason in choices:
                if finish_reason == "length":
                    problems.append("answer cut off at the token limit")
                    continue
                try:
                    codes.append(extract_code(content))
                    answers.append(content)
                except CodeExtractionError as err:
                    problems.append(str(err))
            if codes:
                self.last_retries = list(reasons)
                return codes, answers
            reasons.append("malformed answer: " + "; ".join(problems))
        raise LLMError(f"the LLM gave no usable reward code after {cfg.max_attempts} attempts", reasons)


    def _request(self, messages: list[dict[str, str]], extra: dict[str, object]) -> str:
        """The response body of one request, within one deadline of ``timeout_s`` in all.

        The request runs in a daemon thread that reads the body chunk by chunk and stops at the
        deadline; the caller waits for it at most ``timeout_s``, so a server that trickles its
        answer cannot hold it longer.

        Raises:
            TimeoutError: the deadline passed; the ``openai`` errors of the request otherwise.
        """
        cfg = self.config
        deadline = time.monotonic() + cfg.timeout_s
        result: dict[str, object] = {}

        def read() -> None:
            try:
                with self._client.chat.completions.with_streaming_response.create(
                        model=cfg.model, messages=messages, temperature=cfg.temperature, **extra) as response:
                    chunks, size = [], 0
                    for chunk in response.iter_bytes():
                        chunks.append(chunk)
                        size += len(chunk)
                        if time.monotonic() > deadline:
                            raise TimeoutError
                        if size > MAX_RESPONSE_BYTES:
                            raise ValueError(f"the response is longer than {MAX_RESPONSE_BYTES} bytes")
                result["body"] = b"".join(chunks).decode("utf-8", errors="replace")
            except BaseException as err:  # handed to the caller
                result["error"] = err

        thread = threading.Thread(target=read, daemon=True, name="llm-request")
        thread.start()
        thread.join(max(0.0, deadline - time.monotonic()))
        if thread.is_alive():
            raise TimeoutError
        if "error" in result:
            error = result["error"]
            if isinstance(error, ValueError):
                return json.dumps({"error": str(error)})  # malformed: retried
            raise error  # type: ignore[misc]
        return result["body"]  # type: ignore[return-value]


def _choices(text: str) -> list[tuple[str, str | None]]:
    """``(content, finish_reason)`` of each choice of a chat-completions response body.

    Raises:
        ValueError: the body is not JSON with a non-empty ``choices`` list of messages.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError(f"not JSON: {text[:80]!r}") from None
    choices = data.get("choices") if isinstance(data, dict) else None
    if not isinstance(choices, list) or not choices:
        error = data.get("error") if isinstance(data, dict) else None
        raise ValueError("no 'choices' list" + (f" (error: {str(error)[:200]})" if error else ""))
    out = []
    for choice in choices:
        message = choice.get("message") if isinstance(choice, dict) else None
        content = message.get("content") if isinstance(message, dict) else None
        if content is not None and not isinstance(content, str):
            raise ValueError(f"choices[].message.content: expected text, found {type(content).__name__}")
        out.append((content or "", choice.get("finish_reason") if isinstance(choice, dict) else None))
    return out
