"""The dry run: reward code's first call, in a child process the kernel limits and the worker can kill.

An endless computation that never returns to the interpreter (``10 ** 10 ** 10``, a huge
matrix product) cannot be interrupted inside the training process, and a huge allocation
there can get the whole trainer killed. So the code is first built and called in a child
process: ``RLIMIT_AS`` caps the address space it may add (allocations beyond fail inside the
child), ``RLIMIT_CPU`` its CPU time, ``RLIMIT_FSIZE`` = 0 and ``RLIMIT_CORE`` = 0 forbid file
writes and core dumps, and it is killed when ``seconds`` have passed.

Children are forked by one worker process per trainer (``worker.py``: a fresh interpreter
started with ``python -m``, which has imported torch once), so a dry run costs tens of
milliseconds, not an interpreter start, and nothing of the trainer (its ``__main__``, threads,
CUDA state, open files) is inherited. The worker starts on the first dry run and ends with
the trainer (its stdin closes).
"""

from __future__ import annotations

import atexit
import json
import os
import pickle
import subprocess
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import torch

from grove_rl.llm.sandbox.policy import SandboxError
from grove_rl.llm.sandbox.worker import read_message, write_message

#: How long the worker may take to start (it imports torch).
_START_SECONDS = 120.0
#: How much longer than the dry run's own limit the parent waits for the worker's answer.
_ANSWER_SLACK_SECONDS = 30.0


@dataclass(frozen=True)
class DryRunLimits:
    """What the dry run of reward code may use.

    Attributes:
        seconds: wall-clock time for the child to build the reward and call it once.
        memory_bytes: address space the child may add to what it starts with.
        max_elements: the largest tensor ``torch.zeros``/``ones``/``full``/``arange``/``linspace``
            may make, at every call (not only in the dry run).
        call_seconds: wall-clock time of one call of ``compute_reward``: the dry run's call, and
            every later call in the reward's own process (``calls.py``), which is stopped past it.
            The memory budget holds for that process too.
    """

    seconds: float = 5.0
    memory_bytes: int = 1 << 30
    max_elements: int = 1 << 24
    call_seconds: float = 0.5

    def __post_init__(self) -> None:
        if not (0 < self.seconds <= 600):
            raise ValueError(f"seconds must be in (0, 600], got {self.seconds}")
        if self.memory_bytes < 16 << 20:
            raise ValueError(f"memory_bytes must be at least 16 MiB, got {self.memory_bytes}")
        if self.max_elements < 1:
            raise ValueError(f"max_elements must be >= 1, got {self.max_elements}")
        if not (0 < self.call_seconds <= self.seconds):
            raise ValueError(f"call_seconds must be in (0, seconds], got {self.call_seconds}")

    def as_tuple(self) -> tuple[float, int, int, float]:
        """``(seconds, memory_bytes, max_elements, call_seconds)``, as the worker reads them."""
        return self.seconds, self.memory_bytes, self.max_elements, self.call_seconds


@dataclass(frozen=True)
class DryRunReport:
    """What one dry run measured.

    Attributes:
        seconds: the call's wall-clock time in the child (one thread).
        peak_memory_bytes: how far the child's peak resident memory grew while building and calling.
        shapes: the argument shapes it ran on, in ``PARAMETERS`` order.
        means: mean over the environments of the total (``"total"``) and of each component.
    """

    seconds: float
    peak_memory_bytes: int
    shapes: tuple[tuple[int, ...], ...]
    means: dict[str, float] = field(default_factory=dict)


class _Worker:
    """The one worker process of this trainer, started when first needed, restarted if it dies."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._owner = os.getpid()  # a forked copy of this process must not share the parent's worker

    def _start(self) -> subprocess.Popen:
        root = str(Path(__file__).resolve().parents[3])
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        command = [sys.executable, "-c", "from grove_rl.llm.sandbox.worker import main; main()"]
        process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True)
        if self._answer(process, _START_SECONDS) != b"ready":
            self._stop(process)
            raise SandboxError("the dry-run worker did not start")
        return process

    @staticmethod
    def _answer(process: subprocess.Popen, timeout: float) -> bytes | None:
        """The worker's next message, or None if it gives none within ``timeout`` seconds."""
        result: list[bytes | None] = [None]
        reader = threading.Thread(target=lambda: result.__setitem__(0, read_message(process.stdout)), daemon=True)
        reader.start()
        reader.join(timeout)
        return None if reader.is_alive() else result[0]

    @staticmethod
    def _stop(process: subprocess.Popen) -> None:
        process.kill()
        process.wait()
        for stream in (process.stdin, process.stdout):
            stream.close()

    def request(self, payload: dict, timeout: float) -> dict:
        """Send one dry-run request; the worker's JSON answer.

        Reward code runs in the worker's children, never in the worker, so a worker that dies
        or hangs was ended from outside: it is replaced and the request sent once more.
        """
        data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        with self._lock:
            if self._owner != os.getpid():
                self._process, self._owner = None, os.getpid()  # the parent's worker stays the parent's
            for _ in range(2):
                if self._process is None or self._process.poll() is not None:
                    self._process = self._start()
                try:
                    write_message(self._process.stdin, data)
                    answer = self._answer(self._process, timeout)
                except OSError:  # a broken pipe: the worker is gone
                    answer = None
                if answer is not None:
                    return json.loads(answer)
                self._stop(self._process)
                self._process = None
        raise SandboxError("the dry-run worker gave no answer twice (it is restarted at the next dry run)")

    def close(self) -> None:
        """Stop the worker (it also stops on its own when this process ends)."""
        with self._lock:
            if self._process is not None and self._owner == os.getpid():
                self._stop(self._process)
                self._process = None


_WORKER = _Worker()
atexit.register(_WORKER.close)


def request_worker(payload: dict, timeout: float) -> dict:
    """One request to this trainer's worker (a dry run, or a reward's persistent process); its JSON answer."""
    return _WORKER.request(payload, timeout)


def dry_run(code: str, constants: Mapping[str, object], arguments: Mapping[str, torch.Tensor],
            limits: DryRunLimits) -> DryRunReport:
    """Build ``code`` and call it once on ``arguments`` (copied to the CPU) in a limited child process.

    Raises:
        SandboxError: the code was refused, raised, returned a wrong or non-finite result, ran
            past ``limits.seconds`` or out of ``limits.memory_bytes``, or its process died.
    """
    payload = {
        "code": code,
        "constants": {k: dict(v) if isinstance(v, Mapping) else v for k, v in constants.items()},
        "arrays": {name: t.detach().to("cpu").contiguous().numpy() for name, t in arguments.items()},
        "limits": limits.as_tuple(),
    }
    answer = _WORKER.request(payload, limits.seconds + _ANSWER_SLACK_SECONDS)
    if answer.get("status") != "ok":
        raise SandboxError(str(answer.get("reason", "the dry run failed")))
    return DryRunReport(seconds=float(answer["seconds"]), peak_memory_bytes=int(answer["peak_memory_bytes"]),
                        shapes=tuple(tuple(int(d) for d in s) for s in answer["shapes"]),
                        means={str(k): float(v) for k, v in answer["means"].items()})
