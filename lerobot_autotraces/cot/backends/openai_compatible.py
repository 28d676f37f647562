"""Any OpenAI-compatible chat-completions server (vLLM, Qwen-VL-Max's compatible mode, ...), over httpx.

Not LeRobot's annotation client (lerobot.annotations.steerable_pipeline.vlm_client): that one needs the
`openai` package (not a LeRobot dependency), takes the key's value in its config (`api_key`), leaves
timeouts and retries to the SDK's fixed defaults, and returns parsed JSON or None, so neither token
counts nor a failure's reason reach the caller. An overnight run needs all four, hence this small
client. Images go inline as base64 data URLs; the key is read from the environment variable whose
name the config holds and is sent only in the Authorization header.

The server is not trusted. httpx's timeouts bound each network operation, so a server trickling its
reply a byte at a time could hold a request for ever: each attempt instead runs under one deadline
for the whole request (connect, send, headers, body) on an event loop in a thread of its own, where
cancelling it interrupts whatever it waits on. The body is read up to `max_body_bytes`, and a reply
that is not a chat completion is a failed attempt, retried like a dropped connection. Whatever the
server echoes, the key is replaced by *** in everything taken from a reply (the answer, error text)
before it reaches the cache, report, dataset or log.
"""

import asyncio
import base64
import ipaddress
import itertools
import json
import logging
import math
import os
import random
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import httpx

from ...utils.setting_ranges import Range, check_fields
from .base import BackendUnusable, Prompt, Reply, SampleFailure

logger = logging.getLogger(__name__)
# Status codes no retry can fix for any sample: stop the run instead of failing every sample.
_UNUSABLE = {401, 403, 404}
# An error body is read this far (then cut to _EXCERPT characters once the key is out of it).
_ERROR_BYTES = 64 * 1024
_EXCERPT = 300


@dataclass
class OpenAIConfig:
    # Server URL up to and including /v1 (vLLM: http://localhost:8000/v1); several, comma-separated, share
    # the requests, a failed attempt being retried on the next server.
    base_url: str = "http://localhost:8000/v1"
    # Model name as the server knows it (e.g. Qwen/Qwen2.5-VL-7B-Instruct, qwen-vl-max).
    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"
    # NAME of the environment variable that holds the API key (never the key); unset = no key sent.
    api_key_env: str = "OPENAI_API_KEY"
    # Longest answer, tokens.
    max_tokens: int = 512
    # Sampling temperature.
    temperature: float = 0.2
    # Send response_format={"type": "json_object"} (vLLM and OpenAI accept it; some servers do not).
    json_mode: bool = False
    # Seconds one request may take in all (connect, send, headers and body) before it counts as a timeout.
    timeout_s: float = 120.0
    # Retries after a 429, a 5xx, a timeout, a dropped connection or a reply that is not a chat completion.
    max_retries: int = 6
    # First back-off, seconds; doubled each retry (with jitter), capped at backoff_max_s.
    backoff_s: float = 1.0
    # Longest back-off, seconds (also caps a server's Retry-After).
    backoff_max_s: float = 60.0
    # Longest reply body read, bytes; a longer one is a failed attempt (answers are a few kB).
    max_body_bytes: int = 4 * 2**20

    def __post_init__(self) -> None:
        """Each setting that sizes time or memory within its range: a negative retry count would retry for
        ever."""
        check_fields(self, OPENAI_SETTING_RANGES, prefix="openai.")


OPENAI_SETTING_RANGES: dict[str, Range] = {
    "max_tokens": Range(1, 32768, whole=True),
    "temperature": Range(0.0, 2.0),
    "timeout_s": Range(0.0, 3600.0, low_open=True),
    "max_retries": Range(0, 100, whole=True),
    "backoff_s": Range(0.0, 600.0),
    "backoff_max_s": Range(0.0, 3600.0),
    "max_body_bytes": Range(1024, 256 * 2**20, whole=True),
}


class _Retry(Exception):
    """One attempt failed in a way a later attempt may not (429, 5xx, timeout, connection, bad reply)."""

    def __init__(self, reason: str, retry_after: str | None = None) -> None:
        super().__init__(reason)
        self.reason, self.retry_after = reason, retry_after


def _not_completion(what: str) -> _Retry:
    return _Retry(f"the reply is not a chat completion ({what})")


def _completion(body: Any) -> tuple[str, int, int]:
    """(text, prompt tokens, completion tokens) of a parsed reply; raises _Retry saying what is amiss,
    so that a wrong type anywhere is a failed attempt rather than a traceback that ends the run."""
    if not isinstance(body, dict):
        raise _not_completion("not a JSON object")
    choices = body.get("choices")
    if not isinstance(choices, list) or not choices:
        raise _not_completion("no choices")
    message = choices[0].get("message") if isinstance(choices[0], dict) else None
    if not isinstance(message, dict):
        raise _not_completion("no choices[0].message")
    content = message.get("content")
    if isinstance(content, list) and all(isinstance(part, dict) for part in content):
        content = "".join(part["text"] for part in content if isinstance(part.get("text"), str))  # parts
    if not isinstance(content, str):
        raise _not_completion(f"choices[0].message.content is {'missing' if content is None else 'not text'}")
    usage = body.get("usage")
    if usage is None:
        usage = {}
    if not isinstance(usage, dict):
        raise _not_completion("usage is not an object")
    tokens = []
    for name in ("prompt_tokens", "completion_tokens"):
        value = usage.get(name)
        value = 0 if value is None else value
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not number or value < 0 or (isinstance(value, float) and not math.isfinite(value)):
            raise _not_completion(f"usage.{name} is not a number")
        tokens.append(int(value))
    return content, tokens[0], tokens[1]


def _unencrypted_remote(url: str) -> bool:
    """Plain http to another machine: a key in its Authorization header travels readable."""
    parsed = httpx.URL(url)
    if parsed.scheme != "http" or parsed.host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(parsed.host).is_loopback
    except ValueError:  # a host name
        return True


class OpenAICompatibleBackend:
    needs_images = True

    def __init__(self, config: OpenAIConfig, concurrency: int) -> None:
        self.config = config
        self.identity = f"openai:{config.model}:t={config.temperature}:max={config.max_tokens}"
        self.max_concurrency = concurrency
        self.retries = 0
        self._lock = threading.Lock()
        key = os.environ.get(config.api_key_env) if config.api_key_env else None
        if config.api_key_env and not key:
            logger.warning("$%s is not set: sending requests without an API key.", config.api_key_env)
        self._secret = key or None
        # identity: a compressed body could be far larger than the bytes read to cap it.
        headers = {"Accept-Encoding": "identity", "Content-Type": "application/json"}
        if key:
            headers["Authorization"] = f"Bearer {key}"
        self.servers = [url.strip().rstrip("/") for url in config.base_url.split(",") if url.strip()]
        if not self.servers:
            raise BackendUnusable("--openai.base_url names no server (one URL, or several comma-separated).")
        if key:
            for url in self.servers:
                if _unencrypted_remote(url):
                    logger.warning(
                        "$%s goes to %s over plain http: anyone on the network between can read it; "
                        "use https, or a server on this machine.",
                        config.api_key_env,
                        url,
                    )
        self._clients = {
            url: httpx.AsyncClient(
                base_url=url + "/",
                headers=headers,
                timeout=httpx.Timeout(config.timeout_s),
                limits=httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency),
            )
            for url in self.servers
        }
        # Servers that refused every request (bad key, model or URL): left out of the rotation.
        self._refused: set[str] = set()
        self._turn = itertools.count()
        # httpx logs the server's status line, httpcore (debug) its headers: either may echo the key.
        for name in ("httpx", "httpcore"):
            logging.getLogger(name).setLevel(logging.WARNING)
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="openai-backend", daemon=True)
        self._thread.start()

    def _redact(self, text: str) -> str:
        return text.replace(self._secret, "***") if self._secret else text

    def _messages(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]]) -> list[dict]:
        content: list[dict] = [
            {
                "type": "image_url",
                "image_url": {"url": f"data:{i.mime};base64,{base64.b64encode(i.data).decode()}"},
            }
            for i in prompt.images
        ]
        content.append({"type": "text", "text": prompt.text})
        messages = [{"role": "system", "content": prompt.system}, {"role": "user", "content": content}]
        return messages + [{"role": role, "content": text} for role, text in follow_up]

    def _backoff(self, attempt: int, retry_after: str | None) -> float:
        cfg = self.config
        delay = min(cfg.backoff_s * 2**attempt, cfg.backoff_max_s) * random.uniform(0.5, 1.0)
        if retry_after is not None:
            try:
                wait = float(retry_after)
            except ValueError:
                wait = math.nan
            if math.isfinite(wait):
                delay = max(delay, min(wait, cfg.backoff_max_s))
        return delay

    @staticmethod
    async def _read(response: httpx.Response, limit: int) -> tuple[bytes, bool]:
        """The body up to `limit` bytes, read as it comes (never more than one chunk past the limit),
        and whether there was more."""
        chunks, size = [], 0
        async for chunk in response.aiter_raw():
            chunks.append(chunk)
            size += len(chunk)
            if size > limit:
                return b"".join(chunks)[:limit], True
        return b"".join(chunks), False

    async def _error_text(self, response: httpx.Response) -> str:
        """The start of an error body, key redacted before it is cut (a cut could keep half the key)."""
        data, _ = await self._read(response, _ERROR_BYTES)
        try:
            text = data.decode(response.encoding or "utf-8", errors="replace")
        except LookupError:  # a charset that names no text codec
            text = data.decode("utf-8", errors="replace")
        return self._redact(text)[:_EXCERPT]

    async def _reply(self, response: httpx.Response) -> Reply:
        limit = self.config.max_body_bytes
        too_long = _Retry(f"the reply is over {limit} bytes (--openai.max_body_bytes)")
        if response.headers.get("content-encoding", "").strip().lower() not in ("", "identity"):
            raise _Retry("the reply is compressed though an uncompressed one was asked for")
        try:
            declared = int(response.headers.get("content-length", 0))
        except ValueError:
            declared = 0
        if declared > limit:
            raise too_long
        data, more = await self._read(response, limit)
        if more:
            raise too_long
        try:
            body = json.loads(data)
        except (ValueError, RecursionError):  # not JSON, not UTF-8/16/32, nested too deep
            raise _Retry("the reply is not JSON") from None
        text, prompt_tokens, completion_tokens = _completion(body)
        return Reply(self._redact(text), prompt_tokens, completion_tokens)

    async def _attempt(self, content: bytes, server: str) -> Reply:
        """One request; raises _Retry for what a later attempt can fix, else the final error."""
        cfg = self.config
        try:
            client = self._clients[server]
            async with client.stream("POST", "chat/completions", content=content) as response:
                status = response.status_code
                if status == 200:
                    return await self._reply(response)
                text = "" if status == 429 or status >= 500 else await self._error_text(response)
        except httpx.TimeoutException:
            raise _Retry(f"no reply within {cfg.timeout_s:g} s") from None
        except httpx.RequestError as error:
            raise _Retry(f"connection failed ({type(error).__name__})") from None
        if status in _UNUSABLE:
            where = f"{server} (model {cfg.model!r}, key from ${cfg.api_key_env})"
            self._refused.add(server)
            if len(self._refused) == len(self.servers):
                raise BackendUnusable(f"HTTP {status} from {where}: {text}")
            logger.warning("HTTP %d from %s: %s; leaving that server out.", status, where, text)
            raise _Retry(f"HTTP {status} from {server}")
        if status == 429 or status >= 500:
            raise _Retry(f"HTTP {status}", response.headers.get("retry-after"))
        raise SampleFailure(f"HTTP {status}: {text}")

    async def _post(self, content: bytes) -> Reply:
        """The reply; retries what a later attempt can fix, raises what it cannot."""
        cfg = self.config
        turn = next(self._turn)  # requests take turns over the servers; each retry moves to the next
        for attempt in itertools.count():
            live = [url for url in self.servers if url not in self._refused]
            try:
                async with asyncio.timeout(cfg.timeout_s):
                    return await self._attempt(content, live[(turn + attempt) % len(live)])
            except TimeoutError:
                reason, retry_after = f"no reply within {cfg.timeout_s:g} s", None
            except _Retry as error:
                reason, retry_after = error.reason, error.retry_after
            if attempt == cfg.max_retries:
                tries = f"{attempt + 1} attempt" + ("s" if attempt else "")
                raise SampleFailure(self._redact(f"{reason}; gave up after {tries}"))
            with self._lock:
                self.retries += 1
            if (attempt + 1) % len(live) == 0:  # back off once every server has failed this request
                await asyncio.sleep(self._backoff(attempt // len(live), retry_after))

    def complete(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]] = ()) -> Reply:
        cfg = self.config
        payload = {
            "model": cfg.model,
            "messages": self._messages(prompt, follow_up),
            "max_tokens": cfg.max_tokens,
            "temperature": cfg.temperature,
        }
        if cfg.json_mode:
            payload["response_format"] = {"type": "json_object"}
        # Encoded here, in the caller's thread, not on the event loop every request shares.
        content = json.dumps(payload, separators=(",", ":")).encode()
        return asyncio.run_coroutine_threadsafe(self._post(content), self._loop).result()

    def close(self) -> None:
        if self._loop.is_closed():
            return
        for client in self._clients.values():
            asyncio.run_coroutine_threadsafe(client.aclose(), self._loop).result()
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join()
        self._loop.close()
