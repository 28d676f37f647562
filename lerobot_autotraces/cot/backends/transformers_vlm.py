"""A local transformers vision-language model (AutoProcessor + AutoModelForImageTextToText).

The model's own chat template places the images; one request runs at a time (a single model on one
device gains nothing from threads). Remote code stays off unless asked for.
"""

import io
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from PIL import Image

from .base import Prompt, Reply


@dataclass
class TransformersConfig:
    # Hub id or local directory of an image-text-to-text model with a chat template.
    model: str = "Qwen/Qwen2.5-VL-3B-Instruct"
    # Hub revision (branch, tag or commit).
    revision: str | None = None
    # Device (cpu, cuda, cuda:1, mps); unset = cuda when available, else cpu.
    device: str | None = None
    # Weights dtype: auto (the checkpoint's), float32, bfloat16 or float16.
    dtype: str = "auto"
    # Longest answer, tokens.
    max_new_tokens: int = 512
    # Sampling temperature; 0 = greedy decoding.
    temperature: float = 0.0
    # Run the model repository's own Python code (only for models that need it).
    trust_remote_code: bool = False


class TransformersBackend:
    needs_images = True
    max_concurrency = 1
    retries = 0

    def __init__(self, config: TransformersConfig) -> None:
        from transformers import AutoModelForImageTextToText, AutoProcessor

        self.config = config
        generation = f"t={config.temperature}:max={config.max_new_tokens}"
        self.identity = f"transformers:{config.model}@{config.revision}:{generation}"
        device = config.device or ("cuda" if torch.cuda.is_available() else "cpu")
        dtype = config.dtype if config.dtype == "auto" else getattr(torch, config.dtype)
        common = {"revision": config.revision, "trust_remote_code": config.trust_remote_code}
        self.processor = AutoProcessor.from_pretrained(config.model, **common)
        self.model = AutoModelForImageTextToText.from_pretrained(config.model, dtype=dtype, **common)
        self.model.to(device).eval()
        self._lock = threading.Lock()

    def _messages(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]]) -> list[dict]:
        images = [
            {"type": "image", "image": Image.open(io.BytesIO(i.data)).convert("RGB")} for i in prompt.images
        ]
        messages = [
            {"role": "system", "content": [{"type": "text", "text": prompt.system}]},
            {"role": "user", "content": [*images, {"type": "text", "text": prompt.text}]},
        ]
        return messages + [
            {"role": role, "content": [{"type": "text", "text": text}]} for role, text in follow_up
        ]

    @torch.no_grad()
    def complete(self, prompt: Prompt, follow_up: Sequence[tuple[str, str]] = ()) -> Reply:
        cfg = self.config
        inputs = self.processor.apply_chat_template(
            self._messages(prompt, follow_up),
            add_generation_prompt=True,
            tokenize=True,
            return_dict=True,
            return_tensors="pt",
        ).to(self.model.device, dtype=self.model.dtype)  # casts floating inputs (pixels) only
        sampling = (
            {"do_sample": True, "temperature": cfg.temperature}
            if cfg.temperature > 0
            else {"do_sample": False}
        )
        with self._lock:
            output = self.model.generate(**inputs, max_new_tokens=cfg.max_new_tokens, **sampling)
        prompt_length = inputs["input_ids"].shape[1]
        new_tokens = output[0, prompt_length:]
        text = self.processor.decode(new_tokens, skip_special_tokens=True)
        return Reply(text, prompt_length, int(new_tokens.numel()))

    def close(self) -> None:
        pass
