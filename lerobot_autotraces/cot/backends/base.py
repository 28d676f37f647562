"""What every backend gets (a `Prompt`), gives back (a `Reply`) and raises."""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from ..facts import TrajectoryFacts


@dataclass(frozen=True)
class PromptImage:
    data: bytes
    # MIME type: image/png or image/jpeg.
    mime: str


@dataclass(frozen=True)
class Prompt:
    """One sample's request: system and user text, the images that go with the user text, and the
    facts behind the text (the geometric backend answers from those alone)."""

    system: str
    text: str
    images: tuple[PromptImage, ...]
    facts: TrajectoryFacts


@dataclass(frozen=True)
class Reply:
    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0


class SampleFailure(Exception):
    """This sample's request failed for good (retries used up, request refused); the message is the reason."""


class BackendUnusable(Exception):
    """No request can succeed (bad credentials, unknown model or URL): the run stops."""


class Backend(Protocol):
    # What answers depend on besides the prompt (backend, model, generation settings): part of the cache key.
    identity: str
    # Whether prompts need camera frames and pictures (the geometric backend reads numbers only).
    needs_images: bool
    # Most requests worth running at once.
    max_concurrency: int
    # Requests repeated after a transient fault so far (for the report).
    retries: int

    def complete(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]] = ()) -> Reply:
        """The model's reply to the prompt, continued by (role, text) turns (the re-prompt)."""
        ...

    def close(self) -> None: ...
