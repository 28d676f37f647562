"""A real chat-completions server on 127.0.0.1 (http.server in a thread) with scripted faults.

It answers each request with a valid CoT answer (the meta-actions copied from the prompt's JSON
template) unless a fault is due. Faults follow the order in which distinct prompts first arrive:
the k-th distinct prompt plays `faults[k]`, one fault per request for that prompt (retries and the
re-prompt included), then succeeds.
"""

import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

FAULTS = ("500", "429", "slow", "drop", "badbody", "prose")
_META = re.compile(r'"meta_actions": "([SLR ]+)"')


class ChatServer:
    def __init__(
        self,
        faults: list[list[str]] | None = None,
        key: str | None = None,
        delay_s: float = 0.0,
        slow_s: float = 1.5,
    ) -> None:
        self.faults = faults or []
        self.key, self.delay_s, self.slow_s = key, delay_s, slow_s
        self.lock = threading.Lock()
        self.prompts: dict[str, int] = {}  # first user text -> order of first arrival
        self.served: dict[str, int] = {}  # first user text -> requests so far
        self.requests: list[dict] = []
        self.usage = {"prompt_tokens": 0, "completion_tokens": 0}
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:
                pass

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                fault = server.record(self, body)
                try:
                    server.respond(self, body, fault)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True)

    def __enter__(self) -> "ChatServer":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    @staticmethod
    def first_text(body: dict) -> str:
        user = next(m for m in body["messages"] if m["role"] == "user")
        return next(part["text"] for part in user["content"] if part["type"] == "text")

    def record(self, handler: BaseHTTPRequestHandler, body: dict) -> str | None:
        text = self.first_text(body)
        user = next(m for m in body["messages"] if m["role"] == "user")
        images = [p["image_url"]["url"] for p in user["content"] if p["type"] == "image_url"]
        with self.lock:
            order = self.prompts.setdefault(text, len(self.prompts))
            count = self.served.get(text, 0)
            self.served[text] = count + 1
            script = self.faults[order] if order < len(self.faults) else []
            fault = script[count] if count < len(script) else None
            self.requests.append(
                {
                    "text": text,
                    "fault": fault,
                    "authorization": handler.headers.get("Authorization"),
                    "images": images,
                    "turns": len(body["messages"]),
                    "path": handler.path,
                }
            )
        return fault

    def respond(self, handler: BaseHTTPRequestHandler, body: dict, fault: str | None) -> None:
        if self.key is not None and handler.headers.get("Authorization") != f"Bearer {self.key}":
            return self.send(handler, 401, b'{"error": "invalid api key"}')
        if fault == "drop":
            handler.close_connection = True
            return None
        if fault == "slow":
            time.sleep(self.slow_s)
        if fault in ("500", "429"):
            return self.send(handler, int(fault), b'{"error": "try again"}')
        time.sleep(self.delay_s)
        meta = _META.search(self.first_text(body)).group(1)
        answer = {
            "environment": "A person stands ahead on the left.",
            "action": "Keep right.",
            "meta_actions": meta,
        }
        content = "Sure! Here it is." if fault == "prose" else json.dumps(answer)
        usage = {"prompt_tokens": 100, "completion_tokens": 20}
        payload = json.dumps(
            {"choices": [{"message": {"role": "assistant", "content": content}}], "usage": usage}
        )
        if fault == "badbody":
            return self.send(handler, 200, payload.encode()[:25])
        if fault != "slow":  # the client gave up on a slow reply: it never sees these tokens
            with self.lock:
                for name in usage:
                    self.usage[name] += usage[name]
        return self.send(handler, 200, payload.encode())

    @staticmethod
    def send(handler: BaseHTTPRequestHandler, status: int, data: bytes) -> None:
        handler.send_response(status)
        handler.send_header("Content-Type", "application/json")
        handler.send_header("Content-Length", str(len(data)))
        handler.end_headers()
        handler.wfile.write(data)
