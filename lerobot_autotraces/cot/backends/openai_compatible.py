"""Any OpenAI-compatible chat-completions server (vLLM, Qwen-VL-Max's compatible mode, ...), over httpx.

Not LeRobot's annotation client (lerobot.annotations.steerable_pipeline.vlm_client): that one needs the
`openai` package (not a LeRobot dependency), takes the key's value in its config (`api_key`), leaves
timeouts and retries to the SDK's fixed defaults, and returns parsed JSON or None, so neither token
counts nor a failure's reason reach the caller. An overnight run needs all four, hence this small
client. Images go inline as base64 data URLs; the key is read from the environment variable whose
name the config holds and is sent only in the Authorization header.
"""

import base64
import itertools
import logging
import os
import random
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import httpx

from .base import BackendUnusable, Prompt, Reply, SampleFailure

logger = logging.getLogger(__name__)
# Status codes no retry can fix for any sample: stop the run instead of failing every sample.
_UNUSABLE = {401, 403, 404}


@dataclass
class OpenAIConfig:
    # Server URL up to and including /v1 (vLLM: http://localhost:8000/v1).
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
    # Seconds one request may take (connect, send and read) before it counts as a timeout.
    timeout_s: float = 120.0
    # Retries after a 429, a 5xx, a timeout, a dropped connection or an unreadable body.
    max_retries: int = 6
    # First back-off, seconds; doubled each retry (with jitter), capped at backoff_max_s.
    backoff_s: float = 1.0
    # Longest back-off, seconds (also caps a server's Retry-After).
    backoff_max_s: float = 60.0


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
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        self._client = httpx.Client(
            base_url=config.base_url.rstrip("/") + "/",
            headers=headers,
            timeout=httpx.Timeout(config.timeout_s),
            limits=httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency),
        )
        logging.getLogger("httpx").setLevel(logging.WARNING)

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
                delay = max(delay, min(float(retry_after), cfg.backoff_max_s))
            except ValueError:
                pass
        return delay

    def _post(self, payload: dict) -> dict:
        """The response body; retries what a later attempt can fix, raises what it cannot."""
        cfg = self.config
        for attempt in itertools.count():
            retry_after = None
            try:
                response = self._client.post("chat/completions", json=payload)
            except httpx.TimeoutException:
                reason = f"no reply within {cfg.timeout_s:g} s"
            except httpx.TransportError as error:
                reason = f"connection failed ({type(error).__name__})"
            else:
                status = response.status_code
                if status == 200:
                    try:
                        body = response.json()
                        if isinstance(body["choices"][0]["message"], dict):
                            return body
                    except (ValueError, KeyError, IndexError, TypeError):
                        pass
                    reason = "the server's response is not a chat completion"
                elif status in _UNUSABLE:
                    raise BackendUnusable(
                        f"HTTP {status} from {cfg.base_url} (model {cfg.model!r}, key from "
                        f"${cfg.api_key_env}): {self._redact(response.text[:300])}"
                    )
                elif status == 429 or status >= 500:
                    reason, retry_after = f"HTTP {status}", response.headers.get("retry-after")
                else:
                    raise SampleFailure(f"HTTP {status}: {self._redact(response.text[:300])}")
            if attempt == cfg.max_retries:
                raise SampleFailure(f"{reason}; gave up after {attempt + 1} attempts")
            with self._lock:
                self.retries += 1
            time.sleep(self._backoff(attempt, retry_after))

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
        body = self._post(payload)
        content = body["choices"][0]["message"].get("content") or ""
        if isinstance(content, list):  # some servers return content parts
            content = "".join(part.get("text", "") for part in content if isinstance(part, dict))
        usage = body.get("usage") or {}
        return Reply(
            str(content), int(usage.get("prompt_tokens") or 0), int(usage.get("completion_tokens") or 0)
        )

    def close(self) -> None:
        self._client.close()
