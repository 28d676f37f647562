"""The HTTP and transformers backends, each against a real counterpart (a local server, a tiny VLM)."""

import base64
import logging
import time
import tracemalloc

import numpy as np
import pytest

from lerobot_autotraces.cot.annotate import annotate_sample
from lerobot_autotraces.cot.backends import (
    BackendUnusable,
    OpenAICompatibleBackend,
    OpenAIConfig,
    Prompt,
    PromptImage,
    SampleFailure,
    TransformersBackend,
    TransformersConfig,
)
from lerobot_autotraces.cot.facts import trajectory_facts
from lerobot_autotraces.cot.instruction import SYSTEM, build_instruction
from lerobot_autotraces.cot.meta_actions import MetaActionConfig
from lerobot_autotraces.cot.visual_prompt import encode_image
from tests.cot.chat_server import MALFORMED, ChatServer
from tests.fixtures import LEFT_TURN, navigation_sample

KEY = "sk-test-0123456789abcdef"


def _prompt() -> Prompt:
    s = navigation_sample(LEFT_TURN)
    facts = trajectory_facts(s, MetaActionConfig())
    picture = np.zeros((120, 160, 3), dtype=np.uint8)
    picture[:, :80] = (200, 30, 30)
    images = (PromptImage(*encode_image(picture, "png")), PromptImage(*encode_image(picture, "jpeg")))
    text = build_instruction(s.history, s.future, s.goal, 1.0, facts, ["a frame", "a sketch"], 1.0)
    return Prompt(SYSTEM, text, images, facts)


def _config(url: str, **overrides) -> OpenAIConfig:
    settings = {"timeout_s": 0.5, "backoff_s": 0.01, **overrides}
    return OpenAIConfig(base_url=url, model="test-vlm", api_key_env="AUTOTRACES_TEST_KEY", **settings)


@pytest.mark.parametrize(
    ("url", "warned"),
    [
        ("http://gpu-node:8000/v1", True),
        ("https://api.example.com/v1", False),
        ("http://127.0.0.1:8000/v1", False),
    ],
)
def test_a_key_sent_over_plain_http_to_another_machine_is_warned_about(monkeypatch, caplog, url, warned):
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    with caplog.at_level(logging.WARNING):
        OpenAICompatibleBackend(_config(f"http://localhost:9/v1,{url}"), concurrency=1).close()
    assert ("$AUTOTRACES_TEST_KEY goes to " + url + " over plain http" in caplog.text) is warned
    assert "localhost" not in caplog.text and KEY not in caplog.text


def test_openai_backend_sends_images_inline_and_the_key_in_the_header_only(monkeypatch):
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    prompt = _prompt()
    with ChatServer(key=KEY) as server:
        backend = OpenAICompatibleBackend(_config(server.url), concurrency=2)
        reply = backend.complete(prompt)
        backend.close()
    (request,) = server.requests
    assert request["path"] == "/v1/chat/completions" and request["authorization"] == f"Bearer {KEY}"
    png, jpeg = request["images"]
    assert png.startswith("data:image/png;base64,") and jpeg.startswith("data:image/jpeg;base64,")
    assert base64.b64decode(png.split(",", 1)[1]) == prompt.images[0].data
    assert KEY not in request["text"]
    assert (reply.prompt_tokens, reply.completion_tokens) == (100, 20) and '"meta_actions"' in reply.text


def test_openai_backend_retries_then_gives_up_with_the_reason(monkeypatch):
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    with ChatServer(faults=[["429", "500", "drop", "slow", "badbody"], ["500"] * 9], slow_s=1.0) as server:
        backend = OpenAICompatibleBackend(_config(server.url, max_retries=5), concurrency=1)
        assert '"environment"' in backend.complete(_prompt()).text
        assert backend.retries == 5
        backend.config.max_retries = 2
        other = _prompt()
        other = Prompt(other.system, other.text + " ", other.images, other.facts)
        with pytest.raises(SampleFailure, match=r"HTTP 500; gave up after 3 attempts"):
            backend.complete(other)
        backend.close()


def test_openai_backend_stops_on_a_refused_key(monkeypatch):
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", "sk-wrong-key-42")
    with ChatServer(key=KEY) as server:
        backend = OpenAICompatibleBackend(_config(server.url), concurrency=1)
        with pytest.raises(BackendUnusable, match="HTTP 401") as error:
            backend.complete(_prompt())
        backend.close()
    assert "sk-wrong-key-42" not in str(error.value) and "AUTOTRACES_TEST_KEY" in str(error.value)


def _other(prompt: Prompt, tag: str = " ") -> Prompt:
    """The same prompt with other text: another distinct prompt for the server's fault script."""
    return Prompt(prompt.system, prompt.text + tag, prompt.images, prompt.facts)


# What each malformed 200 reply is reported as.
MALFORMED_REASONS = {
    "notjson": "the reply is not JSON",
    "notobject": "the reply is not a chat completion (not a JSON object)",
    "nochoices": "the reply is not a chat completion (no choices)",
    "emptychoices": "the reply is not a chat completion (no choices)",
    "nomessage": "the reply is not a chat completion (no choices[0].message)",
    "nocontent": "the reply is not a chat completion (choices[0].message.content is missing)",
    "badcontent": "the reply is not a chat completion (choices[0].message.content is not text)",
    "badusage": "the reply is not a chat completion (usage.prompt_tokens is not a number)",
    "deep": "the reply is not JSON",
    "huge": "the reply is over 65536 bytes (--openai.max_body_bytes)",
    "hugestream": "the reply is over 65536 bytes (--openai.max_body_bytes)",
    "gzip": "the reply is compressed though an uncompressed one was asked for",
}


@pytest.mark.parametrize("fault", MALFORMED)
def test_a_malformed_reply_is_a_failed_attempt_retried_then_a_failure_with_its_reason(monkeypatch, fault):
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    with ChatServer(faults=[[fault], [fault] * 9], key=KEY, huge_bytes=2**25) as server:
        config = _config(server.url, timeout_s=5.0, max_retries=2, max_body_bytes=2**16)
        backend = OpenAICompatibleBackend(config, concurrency=1)
        tracemalloc.start()
        try:
            reply = backend.complete(_prompt())  # the first try is malformed, the retry is not
            assert backend.retries == 1 and '"meta_actions"' in reply.text
            with pytest.raises(SampleFailure) as error:
                backend.complete(_other(_prompt()))
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
            backend.close()
    assert str(error.value) == f"{MALFORMED_REASONS[fault]}; gave up after 3 attempts"
    assert backend.retries == 3 and all(r["accept_encoding"] == "identity" for r in server.requests)
    assert peak < 2**23  # 3 x 32 MiB offered by the huge replies: no more than the cap was read


@pytest.mark.parametrize("fault", ["trickle", "tricklehead"])
def test_timeout_bounds_the_whole_request_not_each_read(monkeypatch, fault):
    """A server sending a valid reply one byte every 50 ms never lets a single read time out."""
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    with ChatServer(faults=[[fault]], trickle_s=0.05) as server:
        backend = OpenAICompatibleBackend(_config(server.url, timeout_s=1.0, max_retries=0), concurrency=1)
        start = time.monotonic()
        with pytest.raises(SampleFailure, match=r"^no reply within 1 s; gave up after 1 attempt$"):
            backend.complete(_prompt())
        elapsed = time.monotonic() - start
        assert '"meta_actions"' in backend.complete(_prompt()).text  # the next request is not trickled
        backend.close()
    assert 1.0 <= elapsed < 1.5


def _leaks(text: str) -> bool:
    """Whether text holds the key or a piece of it long enough to matter."""
    return KEY[:10] in text or KEY[-10:] in text


def test_the_key_is_redacted_from_whatever_an_echoing_server_sends_back(monkeypatch, caplog):
    caplog.set_level(logging.DEBUG)
    monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY)
    faults = [["500", "429", "nochoices", "notjson", "gzip"], ["400"]]
    with ChatServer(faults=faults, key=KEY, echo=True) as server:
        backend = OpenAICompatibleBackend(_config(server.url, timeout_s=5.0), concurrency=1)
        reply = backend.complete(_prompt())  # after 5 failed attempts, each echoing the key
        with pytest.raises(SampleFailure) as refused:
            backend.complete(_other(_prompt()))
        backend.close()
        monkeypatch.setenv("AUTOTRACES_TEST_KEY", KEY + "-wrong")
        backend = OpenAICompatibleBackend(_config(server.url), concurrency=1)
        with pytest.raises(BackendUnusable, match="HTTP 401") as unusable:
            backend.complete(_prompt())
        backend.close()
    assert all(r["authorization"].startswith(f"Bearer {KEY}") for r in server.requests)
    assert "Bearer *** / ***" in reply.text  # echoed (once JSON-escaped), parsed, redacted
    assert str(refused.value).startswith("HTTP 400: EEE") and "***" in str(refused.value)
    assert "invalid api key Bearer *** / ***" in str(unusable.value)
    for text in (reply.text, str(refused.value), str(unusable.value), caplog.text):
        assert not _leaks(text), text
    assert not any(_leaks(record.getMessage()) for record in caplog.records)


CHAT_TEMPLATE = (
    "{% for m in messages %}{{ m['role'] }}: {% for c in m['content'] %}"
    "{% if c['type'] == 'image' %}<image>{% else %}{{ c['text'] }}{% endif %}{% endfor %}\n{% endfor %}"
    "{% if add_generation_prompt %}assistant:{% endif %}"
)


@pytest.fixture(scope="module")
def tiny_vlm_dir(tmp_path_factory) -> str:
    """The tiny LLaVA-NeXT-Video saved as a transformers checkpoint with a chat template."""
    from lerobot_autotraces.backbones import load_backbone

    backbone = load_backbone("tiny")
    processor = backbone.processor
    processor.chat_template = CHAT_TEMPLATE
    # The tiny processor counts image tokens without the CLS token the vision tower drops.
    processor.num_additional_image_tokens = 1
    path = tmp_path_factory.mktemp("tiny_vlm")
    backbone.model.save_pretrained(path)
    processor.save_pretrained(path)
    return str(path)


@pytest.mark.slow
def test_transformers_backend_generates_and_an_invalid_answer_fails_after_one_reprompt(tiny_vlm_dir):
    backend = TransformersBackend(
        TransformersConfig(model=tiny_vlm_dir, device="cpu", dtype="float32", max_new_tokens=8)
    )
    prompt = _prompt()
    reply = backend.complete(prompt)
    assert isinstance(reply.text, str) and 1 <= reply.completion_tokens <= 8 and reply.prompt_tokens > 100
    outcome = annotate_sample(backend, prompt)  # a random model writes no JSON
    assert outcome["status"] == "failed" and outcome["replies"] == 2
    assert outcome["reason"].startswith("invalid answer after one re-prompt: ")
    assert outcome["completion_tokens"] <= 16
