"""The trainer's side of a reward's own process: every call after the dry run, bounded in time and memory.

:class:`RewardProcess` asks the dry-run worker for a persistent child (``serve.py``) that runs
one reward's calls under the dry run's memory limit, each call under an alarm of
``call_seconds``; the trainer sends the arguments and waits at most ``call_seconds`` plus a
slack for its answer. A call that overruns, a child that dies and an answer that is not what
was asked for are each one :class:`~grove_rl.llm.sandbox.policy.SandboxError` with the reason;
the trainer never executes reward code, never holds its module-level values and gets its
results as plain floats it checks again (shape, bound, finite).
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import socket
import struct
import tempfile
import time
from collections.abc import Mapping

import numpy as np

from grove_rl.llm.sandbox.dryrun import DryRunLimits, request_worker
from grove_rl.llm.sandbox.namespace import MAX_ABS_REWARD, MAX_COMPONENTS, MAX_NAME_CHARS
from grove_rl.llm.sandbox.policy import SandboxError
from grove_rl.llm.sandbox.serve import HEADER_LENGTH

#: Seconds past ``call_seconds`` the trainer waits before it declares a call timed out (scheduling noise).
CALL_SLACK_SECONDS = 1.0
#: Seconds the child may take to connect and build the reward.
_CONNECT_SECONDS = 60.0
_FRAME = struct.Struct("<Q")
#: Largest JSON header an answer may have.
_MAX_HEADER = 1 << 16


class RewardProcess:
    """One reward's persistent child process (started on the first call, again in a forked trainer)."""

    def __init__(self, code: str, constants: Mapping[str, object], limits: DryRunLimits) -> None:
        self.code, self.constants, self.limits = code, constants, limits
        self._socket: socket.socket | None = None
        self._owner = 0
        self._pending: tuple[float, float, int] | None = None  # (started, deadline, N) of a call sent, not received

    def _connect(self) -> None:
        """Start the child through the worker and take its connection on a private socket."""
        directory = tempfile.mkdtemp(prefix="grove-reward-")
        path = os.path.join(directory, "socket")
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            listener.bind(path)
            listener.listen(1)
            listener.settimeout(_CONNECT_SECONDS)
            request = {"serve": path, "code": self.code, "constants": self.constants,
                       "limits": self.limits.as_tuple()}
            answer = request_worker(request, _CONNECT_SECONDS)
            if answer.get("status") != "ok":
                raise SandboxError(str(answer.get("reason", "the reward's process did not start")))
            try:
                connection, _ = listener.accept()
            except TimeoutError:
                raise SandboxError("the reward's process did not connect") from None
        finally:
            listener.close()
            shutil.rmtree(directory, ignore_errors=True)
        self._socket, self._owner = connection, os.getpid()

    def call(self, arrays: Mapping[str, np.ndarray], num_envs: int) -> tuple[np.ndarray, list[str]]:
        """The ``(1 + C, N)`` values (the total, then each component) and the component names of one call.

        Raises:
            SandboxError: the call failed, overran ``call_seconds``, its process died, or its answer is malformed.
        """
        self.send(arrays, num_envs)
        return self.receive()

    def send(self, arrays: Mapping[str, np.ndarray], num_envs: int) -> None:
        """Start one call: the child computes while the trainer does other work; :meth:`receive` collects it.

        Raises:
            SandboxError: the process could not be started or reached.
        """
        if self._pending is not None:  # an answer nobody collected (the caller failed in between): drop it
            try:
                self.receive()
            except SandboxError:
                pass
        if self._socket is None or self._owner != os.getpid():
            self._connect()
        data = pickle.dumps(dict(arrays), protocol=pickle.HIGHEST_PROTOCOL)
        started = time.monotonic()
        self._pending = (started, started + self.limits.call_seconds + CALL_SLACK_SECONDS, num_envs)
        try:
            self._socket.sendall(_FRAME.pack(len(data)) + data)
        except OSError as error:
            self._pending = None
            self.close()
            raise SandboxError(f"the reward's process ended without an answer ({type(error).__name__})") from None

    def receive(self) -> tuple[np.ndarray, list[str]]:
        """The answer of the call :meth:`send` started (see :meth:`call`), waiting until its deadline at most."""
        if self._pending is None:
            raise SandboxError("no call was started")
        started, deadline, num_envs = self._pending
        self._pending = None
        try:
            (size,) = _FRAME.unpack(self._receive(_FRAME.size, deadline))
            if size > _MAX_HEADER + HEADER_LENGTH.size + (MAX_COMPONENTS + 1) * num_envs * 8:
                raise SandboxError(f"the reward's process sent an answer of {size} bytes, more than asked for")
            message = self._receive(size, deadline)
        except (TimeoutError, EOFError, OSError) as error:
            self.close()
            if time.monotonic() - started >= self.limits.call_seconds:
                raise SandboxError(f"compute_reward did not finish within {self.limits.call_seconds:g} s (its "
                                   "process was stopped): an endless or far too long computation") from None
            raise SandboxError(f"the reward's process ended without an answer ({type(error).__name__})") from None
        return _decode(message, num_envs)

    def _receive(self, size: int, deadline: float) -> bytes:
        """Exactly ``size`` bytes, or ``TimeoutError`` at ``deadline`` / ``EOFError`` when the child is gone."""
        buffer = bytearray(size)
        view, got = memoryview(buffer), 0
        while got < size:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            self._socket.settimeout(left)
            count = self._socket.recv_into(view[got:])
            if count == 0:
                raise EOFError
            got += count
        return bytes(buffer) if size < 64 else buffer

    def close(self) -> None:
        """End the child (it exits when its socket closes, or at its alarm if it is busy)."""
        if self._socket is not None and self._owner == os.getpid():
            self._socket.close()
        self._socket, self._pending = None, None


def _decode(message: bytes | bytearray, num_envs: int) -> tuple[np.ndarray, list[str]]:
    """Parse an answer (``serve.encode_answer``) as data: the values and names, or the child's failure reason."""
    try:
        (length,) = HEADER_LENGTH.unpack_from(message)
        if length > _MAX_HEADER:
            raise ValueError("header too long")
        header = json.loads(bytes(message[HEADER_LENGTH.size:HEADER_LENGTH.size + length]))
        raw = memoryview(message)[HEADER_LENGTH.size + length:]
        if header.get("status") == "failed":
            raise SandboxError(str(header.get("reason", "the call failed"))[:1000])
        if header.get("status") != "ok":
            raise ValueError("no status")
        names, dtype = header["names"], np.dtype({"float32": np.float32, "float64": np.float64}[header["dtype"]])
        if (not isinstance(names, list) or len(names) > MAX_COMPONENTS
                or not all(isinstance(n, str) and 0 < len(n) <= MAX_NAME_CHARS for n in names)):
            raise ValueError("bad component names")
        if len(raw) != (1 + len(names)) * num_envs * dtype.itemsize:
            raise ValueError(f"{len(raw)} bytes of values")
    except SandboxError:
        raise
    except (ValueError, KeyError, TypeError, struct.error) as error:
        raise SandboxError(f"the reward's process sent a malformed answer ({error})") from None
    values = np.frombuffer(raw, dtype=dtype).reshape(1 + len(names), num_envs)
    if not values.flags.writeable:  # a bytes message (the socket's are bytearrays): torch wants writable memory
        values = values.copy()
    if not float(np.abs(values).max(initial=0.0)) <= MAX_ABS_REWARD:  # nan fails too
        raise SandboxError(f"the values exceed the bound |r| <= {MAX_ABS_REWARD:g} or are not finite")
    return values, names
