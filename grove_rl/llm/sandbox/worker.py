"""The dry-run worker: a clean interpreter that has imported torch once and forks one child per dry run.

Run as ``python -m grove_rl.llm.sandbox.worker`` by ``dryrun.py``, never by hand. It reads
requests from stdin (length-prefixed pickles, written by the trusted parent) and answers each
on its original stdout with a length-prefixed JSON object (never a pickle: what comes back was
computed next to untrusted code, so it is parsed as data only). fd 1 itself is pointed at
stderr, so nothing but the worker writes to the parent's pipe.

A dry-run request forks a child that sets its kernel limits, builds the reward, calls it once,
checks the result and writes JSON to a pipe; the worker waits at most ``seconds`` and kills it.
A serve request (``"serve"`` holding a Unix socket path) forks a persistent child for one
reward's later calls (``serve.py``: the same limits, each call under its own alarm) and answers
at once with the child's pid. Children of this worker start in milliseconds because torch is
already imported; the worker itself never runs reward code.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import pickle
import resource
import select
import signal
import struct
import sys
import time
import warnings

import torch

from grove_rl.llm.sandbox.namespace import check_output, describe_exception, load_function
from grove_rl.llm.sandbox.policy import SandboxError

_HEADER = struct.Struct("<Q")


def read_message(stream) -> bytes | None:
    """One length-prefixed message from a binary stream, or None at its end."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        return None
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    return data if len(data) == size else None


def write_message(stream, data: bytes) -> None:
    """One length-prefixed message to a binary stream."""
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _status_kib(key: str) -> int:
    """A ``kB`` line of ``/proc/self/status`` (``VmSize``, ``VmHWM``), 0 where there is none."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def limit_self(seconds: float | None, memory_bytes: int) -> None:
    """Address space: what the child has plus ``memory_bytes``; CPU time (None: unlimited, for a
    persistent child whose calls each have an alarm); no file writes, no core dumps."""
    address_space = _status_kib("VmSize") * 1024 + memory_bytes
    resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))
    if seconds is not None:
        cpu = math.ceil(seconds) + 1
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def is_out_of_memory(error: BaseException) -> bool:
    """An allocation refused by the address-space limit (Python's or torch's allocator)."""
    text = str(error)
    return isinstance(error, MemoryError) or (
        isinstance(error, RuntimeError) and ("can't allocate memory" in text or "Cannot allocate memory" in text))


def _run(request: dict) -> dict:
    """In the child: build and call the reward once; the JSON-able answer."""
    seconds, memory_bytes, max_elements, call_seconds = request["limits"]
    limit_self(seconds, memory_bytes)
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    start_peak = _status_kib("VmHWM") * 1024
    arrays = request["arrays"]
    try:
        function = load_function(request["code"], request["constants"], max_elements)
        args = {name: torch.from_numpy(array) for name, array in arrays.items()}
        started = time.perf_counter()
        output = function(**args)
        elapsed = time.perf_counter() - started
        total, components = check_output(output, next(iter(arrays.values())).shape[0])
        means = {"total": float(total.mean()), **{k: float(v.mean()) for k, v in components.items()}}
    except SandboxError as error:
        return {"status": "refused", "reason": error.reason}
    except BaseException as error:  # whatever the code did is a reason for the LLM
        if is_out_of_memory(error):
            return {"status": "refused", "reason": f"the dry run ran out of its memory budget "
                                                   f"({memory_bytes / 2**30:.3g} GiB): {describe_exception(error)}"}
        return {"status": "refused", "reason": describe_exception(error)}
    peak = max(0, _status_kib("VmHWM") * 1024 - start_peak)
    if elapsed > call_seconds:
        return {"status": "refused", "reason": f"one call took {elapsed:.3g} s; a reward call may take at most "
                                               f"{call_seconds:g} s (it runs at every environment step): use "
                                               "whole-batch tensor operations instead of Python loops"}
    return {"status": "ok", "seconds": elapsed, "peak_memory_bytes": peak,
            "shapes": [list(a.shape) for a in arrays.values()], "means": means}


def die_with_parent() -> None:
    """Ask Linux to kill this child if the worker dies first (``PR_SET_PDEATHSIG``); elsewhere its CPU limit ends it."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _start_server(request: dict, answers_fd: int) -> dict:
    """Fork the persistent child of one reward (``serve.py``); the answer holds its pid."""
    from grove_rl.llm.sandbox.serve import serve

    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 1
        try:
            os.close(answers_fd)  # only the worker answers the trainer's requests
            os.close(0)
            die_with_parent()
            serve(request)
            code = 0
        finally:
            os._exit(code)
    _SERVERS.add(pid)
    return {"status": "ok", "pid": pid}


#: The pids of the persistent children not yet reaped.
_SERVERS: set[int] = set()


def _reap_servers() -> None:
    """Collect the persistent children that ended (so none stays a zombie)."""
    for pid in list(_SERVERS):
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            done = pid
        if done:
            _SERVERS.discard(pid)


def _serve(request: dict) -> dict:
    """Fork a child for ``request``, wait for its answer at most the time limit, kill it if need be."""
    seconds, memory_bytes, _, _ = request["limits"]
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(read_end)
        die_with_parent()
        try:
            answer = json.dumps(_run(request)).encode()
        except BaseException as error:  # even a failure to answer is an answer
            answer = json.dumps({"status": "refused", "reason": describe_exception(error, "the dry run")}).encode()
        with os.fdopen(write_end, "wb") as pipe:
            pipe.write(answer)
        os._exit(0)
    os.close(write_end)
    chunks, deadline, timed_out = [], time.monotonic() + seconds, False
    with os.fdopen(read_end, "rb", buffering=0) as pipe:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([pipe], [], [], left)[0]:
                timed_out = True
                break
            chunk = pipe.read(1 << 16)
            if not chunk:
                break
            chunks.append(chunk)
    if timed_out:
        os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    if timed_out:
        return {"status": "refused", "reason": f"the dry run did not finish within {seconds:g} s: an endless or far "
                                               "too long computation (loops are capped, the work inside them is not)"}
    if os.WIFSIGNALED(status):
        name = signal.Signals(os.WTERMSIG(status)).name
        what = "CPU-time" if name == "SIGXCPU" else f"{memory_bytes / 2**30:.3g} GiB memory"
        return {"status": "refused", "reason": f"the dry run was killed by {name} (its {what} limit)"}
    try:
        return json.loads(b"".join(chunks))
    except ValueError:
        return {"status": "refused", "reason": "the dry run ended without an answer"}


def main() -> None:
    """Serve requests until stdin closes."""
    requests = sys.stdin.buffer
    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # stray writes to fd 1 (by torch, by a child) go to stderr, never into the answers
    write_message(answers, b"ready")
    while (data := read_message(requests)) is not None:
        _reap_servers()
        request = pickle.loads(data)  # from the trusted trainer
        answer = _start_server(request, answers.fileno()) if "serve" in request else _serve(request)
        write_message(answers, json.dumps(answer).encode())


if __name__ == "__main__":
    main()
