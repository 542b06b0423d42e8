"""The persistent child that runs one reward's calls after its dry run: the trainer never runs reward code.

Forked by the dry-run worker (``worker.py``) on a serve request, it connects to the trainer's
Unix socket, sets the dry run's kernel limits (``RLIMIT_AS`` = its address space +
``memory_bytes``, no file writes, no core dumps), builds the reward once and then answers one
call per message. Each call runs under a wall-clock alarm of ``call_seconds`` whose signal keeps
its default action, so a call that overruns (a C-level big-int power, a huge matrix product)
ends the process wherever it is; the trainer sees the socket close and reports the time-out.

Messages: the trainer sends the arguments as a pickle of numpy arrays (the trainer is trusted);
the answer is :func:`encode_answer`'s framing, a JSON header and raw floats, which the trainer
parses as data only (``calls.py``).
"""

from __future__ import annotations

import json
import pickle
import signal
import socket
import struct
import warnings

import numpy as np
import torch

from grove_rl.llm.sandbox.namespace import check_output, describe_exception, load_function
from grove_rl.llm.sandbox.policy import SandboxError
from grove_rl.llm.sandbox.worker import is_out_of_memory, limit_self, read_message, write_message

#: The JSON header's length, before the header and the raw values.
HEADER_LENGTH = struct.Struct("<I")


def encode_answer(header: dict, values: np.ndarray | None = None) -> bytes:
    """``header`` as JSON (length-prefixed), then ``values``' raw bytes (C order)."""
    text = json.dumps(header).encode()
    raw = b"" if values is None else np.ascontiguousarray(values).tobytes()
    return HEADER_LENGTH.pack(len(text)) + text + raw


def _answer(function, arrays: dict[str, np.ndarray], memory_bytes: int) -> bytes:
    """One call's answer: the total and components as one ``(1 + C, N)`` array, or the failure."""
    try:
        arguments = {name: torch.from_numpy(array) for name, array in arrays.items()}
        output = function(**arguments)
        total, components = check_output(output, next(iter(arrays.values())).shape[0])
        dtype = torch.float64 if total.dtype == torch.float64 else torch.float32
        values = torch.stack([total, *components.values()]).to(dtype).numpy()
        return encode_answer({"status": "ok", "names": list(components), "dtype": str(values.dtype)}, values)
    except SandboxError as error:
        return encode_answer({"status": "failed", "reason": error.reason})
    except BaseException as error:  # whatever the code did is a reason for the LLM
        reason = describe_exception(error)
        if is_out_of_memory(error):
            reason = f"the call ran out of its memory budget ({memory_bytes / 2**30:.3g} GiB): {reason}"
        return encode_answer({"status": "failed", "reason": reason})


def serve(request: dict) -> None:
    """Connect to ``request["serve"]`` and answer calls until the trainer closes the socket."""
    seconds, memory_bytes, max_elements, call_seconds = request["limits"]
    connection = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    connection.connect(request["serve"])
    limit_self(None, memory_bytes)
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    signal.signal(signal.SIGALRM, signal.SIG_DFL)  # an alarm ends the process, whatever it is doing
    reader, writer = connection.makefile("rb"), connection.makefile("wb")
    function, failure = None, None
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        function = load_function(request["code"], request["constants"], max_elements)
    except SandboxError as error:
        failure = error.reason
    except BaseException as error:
        failure = describe_exception(error, "the module level")
    signal.setitimer(signal.ITIMER_REAL, 0)
    while (data := read_message(reader)) is not None:
        arrays = pickle.loads(data)  # from the trusted trainer
        if failure is not None:
            write_message(writer, encode_answer({"status": "failed", "reason": failure}))
            continue
        signal.setitimer(signal.ITIMER_REAL, call_seconds)
        answer = _answer(function, arrays, memory_bytes)
        signal.setitimer(signal.ITIMER_REAL, 0)
        write_message(writer, answer)
