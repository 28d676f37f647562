"""Rationale backends: an OpenAI-compatible server, a local transformers VLM, an offline geometric one."""

from .base import Backend, BackendUnusable, Prompt, PromptImage, Reply, SampleFailure
from .geometric import GeometricBackend, GeometricConfig
from .openai_compatible import OpenAICompatibleBackend, OpenAIConfig
from .transformers_vlm import TransformersBackend, TransformersConfig

BACKENDS = ("geometric", "openai", "transformers")

__all__ = [
    "BACKENDS",
    "Backend",
    "BackendUnusable",
    "GeometricBackend",
    "GeometricConfig",
    "OpenAICompatibleBackend",
    "OpenAIConfig",
    "Prompt",
    "PromptImage",
    "Reply",
    "SampleFailure",
    "TransformersBackend",
    "TransformersConfig",
]
