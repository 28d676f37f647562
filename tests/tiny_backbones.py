"""Tiny hub-style backbone folders of the other supported families, built in the test, saved as on the Hub."""

from pathlib import Path

from transformers import (
    CLIPVisionConfig,
    LlavaOnevisionConfig,
    LlavaOnevisionForConditionalGeneration,
    LlavaOnevisionImageProcessor,
    LlavaOnevisionProcessor,
    LlavaOnevisionVideoProcessor,
    Qwen2Config,
)

from lerobot_autotraces.backbones import tiny as tiny_module
from lerobot_autotraces.backbones.llava import MEDIA_TOKENS

CHATML_TOKENS = ("<|im_start|>", "<|im_end|>")
# LLaVA-OneVision's chat template (ChatML), as transformers' conversion script writes it.
_PARTS = "{% for content in message['content'] | selectattr('type', 'equalto', '"
ONEVISION_CHAT_TEMPLATE = (
    "{% for message in messages %}{{'<|im_start|>' + message['role'] + '\\n'}}"
    f"{_PARTS}image') %}}{{{{ '<image>\\n' }}}}{{% endfor %}}"
    f"{_PARTS}video') %}}{{{{ '<video>\\n' }}}}{{% endfor %}}"
    f"{_PARTS}text') %}}{{{{ content['text'] }}}}{{% endfor %}}"
    "{{'<|im_end|>' + '\\n'}}{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\\n' }}{% endif %}"
)


def save_tiny_onevision(folder: Path, chat_template: str | None = None) -> Path:
    """A random LLaVA-OneVision (Qwen2 language model) with the tiny tokenizer, saved to `folder`."""
    tokenizer = tiny_module.tiny_tokenizer()
    tokenizer.add_tokens([*MEDIA_TOKENS, *CHATML_TOKENS], special_tokens=True)  # Qwen2's has these
    size = {"height": 56, "width": 56}
    processor = LlavaOnevisionProcessor(
        image_processor=LlavaOnevisionImageProcessor(size=size, image_grid_pinpoints=[[56, 56]]),
        tokenizer=tokenizer,
        video_processor=LlavaOnevisionVideoProcessor(size=size),
        num_image_tokens=16,
        vision_feature_select_strategy="default",
        chat_template=chat_template,
    )
    text = Qwen2Config(hidden_size=64, intermediate_size=128, num_hidden_layers=2, num_attention_heads=4)
    text.vocab_size, text.num_key_value_heads = len(tokenizer), 2
    config = LlavaOnevisionConfig(
        vision_config=CLIPVisionConfig(**tiny_module.VISION_CONFIG),
        text_config=text,
        video_token_index=processor.video_token_id,
        image_token_index=processor.image_token_id,
        vision_feature_layer=-2,
        vision_feature_select_strategy="default",
        image_grid_pinpoints=[[56, 56]],
    )
    LlavaOnevisionForConditionalGeneration(config).save_pretrained(folder)
    processor.save_pretrained(folder)
    return folder
