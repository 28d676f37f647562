"""The HTTP and transformers backends, each against a real counterpart (a local server, a tiny VLM)."""

import base64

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
from tests.chat_server import ChatServer
from tests.test_cot_instruction import LEFT, sample

KEY = "sk-test-0123456789abcdef"


def _prompt() -> Prompt:
    s = sample(LEFT)
    facts = trajectory_facts(s, MetaActionConfig())
    picture = np.zeros((120, 160, 3), dtype=np.uint8)
    picture[:, :80] = (200, 30, 30)
    images = (PromptImage(*encode_image(picture, "png")), PromptImage(*encode_image(picture, "jpeg")))
    text = build_instruction(s.history, s.future, s.goal, 1.0, facts, ["a frame", "a sketch"], 1.0)
    return Prompt(SYSTEM, text, images, facts)


def _config(url: str, **overrides) -> OpenAIConfig:
    return OpenAIConfig(
        base_url=url,
        model="test-vlm",
        api_key_env="AUTOTRACES_TEST_KEY",
        timeout_s=0.5,
        backoff_s=0.01,
        **overrides,
    )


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
