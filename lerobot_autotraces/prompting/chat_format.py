"""Questions in the backbone's own chat format: the user turn (the clip, then the text) and the opening of
the assistant's turn, rendered by the processor's chat template. LLaVA-NeXT-Video:
`USER: <video>\\n... ASSISTANT:`; LLaVA-OneVision (ChatML):
`<|im_start|>user\\n<video>\\n...<|im_end|>\\n<|im_start|>assistant\\n`.

A processor whose template cannot place a video (none, or a text-only one such as the embedded SmolLM2's)
gets LLaVA-NeXT-Video's, the family the embedded backbones are built as.
"""

from transformers import PreTrainedTokenizerBase, ProcessorMixin

# LLaVA-NeXT-Video-7B's (Vicuna) chat template, with the clip placed like its images.
LLAVA_NEXT_VIDEO_TEMPLATE = (
    "{% for message in messages %}"
    "{{ message['role'].upper() + ': ' }}"
    "{% for content in message['content'] | selectattr('type', 'equalto', 'video') %}"
    "{{ '<video>\\n' }}"
    "{% endfor %}"
    "{% for content in message['content'] | selectattr('type', 'equalto', 'text') %}"
    "{{ content['text'] + ' ' }}"
    "{% endfor %}"
    "{% endfor %}"
    "{% if add_generation_prompt %}{{ 'ASSISTANT:' }}{% endif %}"
)


def video_chat_template(processor: ProcessorMixin) -> str:
    """The processor's chat template when it can place a video, else LLaVA-NeXT-Video's."""
    template = getattr(processor, "chat_template", None)
    return template if isinstance(template, str) and "video" in template else LLAVA_NEXT_VIDEO_TEMPLATE


def render_question(tokenizer: PreTrainedTokenizerBase, template: str, text: str) -> str:
    """One user turn holding the clip and `text`, ending where the assistant's answer starts."""
    messages = [{"role": "user", "content": [{"type": "video"}, {"type": "text", "text": text}]}]
    return tokenizer.apply_chat_template(
        messages, chat_template=template, add_generation_prompt=True, tokenize=False
    )
