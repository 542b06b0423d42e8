"""A loopback OpenAI-compatible chat-completions server with scripted answers, for tests.

    with scripted_server(["```python\\ndef compute_reward(...): ...\\n```"]) as server:
        writer = RewardWriter(LLMConfig(model="m", base_url=server.base_url, ...))
        ...
        server.requests  # the JSON bodies received, in order

It answers ``POST /v1/chat/completions`` only, with the next item of the script: a string is
one choice's content; a :class:`Reply` can also hold several choices, an HTTP error status, a
delay (to make the client time out), a slow trickle of the body, a finish reason or a raw
(malformed) body. Past the end of the script every request
gets HTTP 400, which clients do not retry, so no loop runs unbounded. It binds 127.0.0.1 on a
free port and stops when the ``with`` block ends (a delayed reply is cut short then).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass(frozen=True)
class Reply:
    """One scripted answer."""

    content: str | list[str] = ""
    """The message content, or one content per choice."""
    status: int = 200
    """HTTP status; not 200 sends an OpenAI-style error body instead of choices."""
    delay_s: float = 0.0
    """Seconds to wait before answering."""
    finish_reason: str = "stop"
    """Every choice's finish reason (``"length"``: cut off at the token limit)."""
    raw: str | None = None
    """A body to send as it is (status ``status``), instead of the choices; for malformed responses."""
    trickle_s: float = 0.0
    """Send the headers at once, then the body one byte every ``trickle_s`` seconds (a slow-trickle server)."""


@dataclass
class ScriptedServer:
    """A running scripted server: its base URL and what it received."""

    base_url: str
    requests: list[dict] = field(default_factory=list)
    """The JSON body of every chat-completions request, in order of arrival."""


@contextmanager
def scripted_server(answers: Sequence[str | Reply]) -> Iterator[ScriptedServer]:
    """Serve ``answers`` in order on 127.0.0.1 (a free port) for the length of the ``with`` block."""
    script = [a if isinstance(a, Reply) else Reply(content=a) for a in answers]
    lock, stop = threading.Lock(), threading.Event()
    state: ScriptedServer

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: object) -> None:
            """Keep test output quiet."""

        def _send(self, status: int, body: dict) -> None:
            """Answer with ``body`` as JSON."""
            self._send_bytes(status, json.dumps(body).encode())

        def _send_bytes(self, status: int, data: bytes, trickle_s: float = 0.0) -> None:
            """Answer with ``data`` (a byte every ``trickle_s`` s if set); a client that already gave up is no error."""
            try:
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                if not trickle_s:
                    self.wfile.write(data)
                    return
                self.wfile.flush()
                for i in range(len(data)):
                    if stop.wait(trickle_s):
                        return
                    self.wfile.write(data[i:i + 1])
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):  # the client gave up (time-out)
                pass

        def do_POST(self) -> None:
            """Answer one chat-completions request with the next scripted reply."""
            if self.path.rstrip("/") != "/v1/chat/completions":
                self._send(404, {"error": {"message": f"no route {self.path}", "type": "not_found"}})
                return
            body = json.loads(self.rfile.read(int(self.headers.get("Content-Length", 0))) or b"{}")
            with lock:
                index = len(state.requests)
                state.requests.append(body)
            if index >= len(script):
                self._send(400, {"error": {"message": f"script exhausted after {len(script)} answers",
                                           "type": "invalid_request_error"}})
                return
            reply = script[index]
            if stop.wait(reply.delay_s):
                return
            if reply.raw is not None:
                self._send_bytes(reply.status, reply.raw.encode())
                return
            if reply.status != 200:
                self._send(reply.status, {"error": {"message": f"scripted status {reply.status}",
                                                    "type": "server_error"}})
                return
            contents = reply.content if isinstance(reply.content, list) else [reply.content]
            self._send_bytes(200, json.dumps({
                "id": f"chatcmpl-{index}", "object": "chat.completion", "created": int(time.time()),
                "model": body.get("model", ""),
                "choices": [{"index": i, "message": {"role": "assistant", "content": c},
                             "finish_reason": reply.finish_reason} for i, c in enumerate(contents)],
                "usage": {"prompt_tokens": 0, "completion_tokens": 0, "total_tokens": 0},
            }).encode(), reply.trickle_s)

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    state = ScriptedServer(base_url=f"http://127.0.0.1:{server.server_address[1]}/v1")
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield state
    finally:
        stop.set()
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
