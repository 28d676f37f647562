"""A real chat-completions server on 127.0.0.1 (http.server in a thread) with scripted faults.

It answers each request with a valid CoT answer (the meta-actions copied from the prompt's JSON
template) unless a fault is due. Faults follow the order in which distinct prompts first arrive:
the k-th distinct prompt plays `faults[k]`, one fault per request for that prompt (retries and the
re-prompt included), then succeeds. With `echo`, the server plays a hostile one: the Authorization
header it got and the bare key go into every answer, error body, header and status line.
"""

import gzip
import json
import re
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

# Transport faults and answers the client must re-prompt.
FAULTS = ("500", "429", "400", "slow", "drop", "badbody", "prose", "trickle", "tricklehead")
# 200 replies that are not a chat completion (each a failed attempt for the client).
MALFORMED = (
    "notjson",
    "notobject",
    "nochoices",
    "emptychoices",
    "nomessage",
    "nocontent",
    "badcontent",
    "badusage",
    "deep",
    "huge",
    "hugestream",
    "gzip",
)
_META = re.compile(r'"meta_actions": "([SLR ]+)"')


class ChatServer:
    def __init__(
        self,
        faults: list[list[str]] | None = None,
        key: str | None = None,
        delay_s: float = 0.0,
        slow_s: float = 1.5,
        echo: bool = False,
        trickle_s: float = 0.05,
        huge_bytes: int = 8 * 2**20,
    ) -> None:
        self.faults = faults or []
        self.key, self.delay_s, self.slow_s = key, delay_s, slow_s
        self.echo, self.trickle_s, self.huge_bytes = echo, trickle_s, huge_bytes
        self.lock = threading.Lock()
        self.prompts: dict[str, int] = {}  # first user text -> order of first arrival
        self.served: dict[str, int] = {}  # first user text -> requests so far
        self.requests: list[dict] = []
        self.usage = {"prompt_tokens": 0, "completion_tokens": 0}
        self.sent_bytes = 0  # body bytes written for the huge faults before the client hung up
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
                    pass  # the client gave up (timeout, body too long)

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
                    "accept_encoding": handler.headers.get("Accept-Encoding"),
                    "images": images,
                    "turns": len(body["messages"]),
                    "path": handler.path,
                }
            )
        return fault

    def leak(self, handler: BaseHTTPRequestHandler) -> str:
        """What an echoing server hands back: the Authorization header and the bare key."""
        if not self.echo:
            return ""
        authorization = handler.headers.get("Authorization") or ""
        return f"{authorization} / {authorization.removeprefix('Bearer ')}"

    def respond(self, handler: BaseHTTPRequestHandler, body: dict, fault: str | None) -> None:
        leak = self.leak(handler)
        if self.key is not None and handler.headers.get("Authorization") != f"Bearer {self.key}":
            return self.send(handler, 401, json.dumps({"error": f"invalid api key {leak}"}).encode(), leak)
        if fault == "drop":
            handler.close_connection = True
            return None
        if fault == "slow":
            time.sleep(self.slow_s)
        if fault in ("500", "429"):
            return self.send(handler, int(fault), json.dumps({"error": f"try again {leak}"}).encode(), leak)
        if fault == "400":  # the key straddles the 300th character, where the client cuts error text
            bare = leak.rpartition(" / ")[2]
            return self.send(handler, 400, ("E" * 287 + bare + " " + leak).encode(), leak)
        time.sleep(self.delay_s)
        meta = _META.search(self.first_text(body)).group(1)
        answer = {
            "environment": f"A person stands ahead on the left. {leak}".strip(),
            "action": "Keep right.",
            "meta_actions": meta,
        }
        content = "Sure! Here it is." if fault == "prose" else json.dumps(answer)
        usage = {"prompt_tokens": 100, "completion_tokens": 20}
        completion = {"choices": [{"message": {"role": "assistant", "content": content}}], "usage": usage}
        payload = json.dumps(completion)
        if leak:  # the key once more, its first letter JSON-escaped: only parsing reveals it
            bare = leak.rpartition(" / ")[2]
            payload = payload.replace(bare, f"\\u{ord(bare[0]):04x}{bare[1:]}", 1)
        data = payload.encode()
        if fault in MALFORMED:
            return self.malformed(handler, fault, completion, leak)
        if fault == "badbody":
            return self.send(handler, 200, data[:25])
        if fault in ("trickle", "tricklehead"):
            return self.trickle(handler, data, headers_too=fault == "tricklehead")
        if fault != "slow":  # the client gave up on a slow reply: it never sees these tokens
            with self.lock:
                for name in usage:
                    self.usage[name] += usage[name]
        return self.send(handler, 200, data, leak)

    def malformed(self, handler: BaseHTTPRequestHandler, fault: str, completion: dict, leak: str) -> None:
        message = completion["choices"][0]["message"]
        bodies = {
            "notjson": f"<html><body>502 Bad Gateway {leak}</body></html>",
            "notobject": [1, 2, leak],
            "nochoices": {"object": "error", "message": f"overloaded {leak}"},
            "emptychoices": {"choices": [], "usage": completion["usage"]},
            "nomessage": {"choices": [{"text": message["content"]}]},
            "nocontent": {"choices": [{"message": {"role": "assistant", "refusal": leak}}]},
            "badcontent": {"choices": [{"message": {"role": "assistant", "content": 42}}]},
            "badusage": {**completion, "usage": {"prompt_tokens": "many", "completion_tokens": 20}},
            "deep": "[" * 50_000,
        }
        if fault in bodies:
            value = bodies[fault]
            return self.send(handler, 200, (value if isinstance(value, str) else json.dumps(value)).encode())
        if fault == "gzip":  # compressed although the client asked for identity
            data = gzip.compress(json.dumps(completion).encode())
            return self.send(handler, 200, data, leak, {"Content-Encoding": "gzip"})
        # huge: declared by Content-Length; hugestream: undeclared, ended by closing the connection.
        handler.send_response(200)
        handler.send_header("Content-Type", "application/json")
        if fault == "huge":
            handler.send_header("Content-Length", str(self.huge_bytes))
        handler.end_headers()
        chunk = b" " * 2**16
        for _ in range(self.huge_bytes // len(chunk)):
            handler.wfile.write(chunk)
            with self.lock:
                self.sent_bytes += len(chunk)
        return None

    def trickle(self, handler: BaseHTTPRequestHandler, data: bytes, headers_too: bool) -> None:
        """A valid reply sent one byte every trickle_s: each read gets something, the whole never ends."""
        head = (
            f"HTTP/1.0 200 OK\r\nContent-Type: application/json\r\nContent-Length: {len(data)}\r\n\r\n"
        ).encode()
        if not headers_too:
            handler.wfile.write(head)
        for byte in (head if headers_too else b"") + data:
            handler.wfile.write(bytes([byte]))
            time.sleep(self.trickle_s)

    @staticmethod
    def send(
        handler: BaseHTTPRequestHandler,
        status: int,
        data: bytes,
        leak: str = "",
        headers: dict[str, str] | None = None,
    ) -> None:
        handler.send_response(status, f"Status {leak}" if leak else None)
        handler.send_header("Content-Type", "application/json")
        handler.send_header("Content-Length", str(len(data)))
        if leak:
            handler.send_header("X-Echo", leak)
            handler.send_header("Retry-After", leak)
        for name, value in (headers or {}).items():
            handler.send_header(name, value)
        handler.end_headers()
        handler.wfile.write(data)
