"""One sample's request: the instruction text, the pictures, and the hash that keys the cache.

The hash covers everything the answer depends on (instruction text with all its numbers, which
frames are shown and how they are drawn, backend and model), and is computed before any frame is
decoded, so a rerun skips finished samples without touching the video.
"""

import hashlib
import json
from dataclasses import asdict, dataclass, field

from ..camera import CameraModel
from ..dataset_contract import IMAGE_KEY
from .backends import Prompt, PromptImage
from .facts import TrajectoryFacts, trajectory_facts
from .instruction import SYSTEM, build_instruction
from .meta_actions import MetaActionConfig
from .samples import FrameReader, NavigationSample
from .visual_prompt import DrawConfig, draw_on_camera, draw_top_down, encode_image

PROMPT_VERSION = 1


@dataclass
class PromptConfig:
    # Camera whose frames the VLM sees.
    image_key: str = IMAGE_KEY
    # Camera frames sent, oldest first, the last one at t.
    camera_frames: int = 4
    # Dataset frames between two frames sent.
    frame_stride: int = 2
    # Seconds of ground-truth future described, drawn and labelled.
    horizon_s: float = 10.0
    # Image encoding: png or jpeg.
    image_format: str = "png"
    # How the trajectory pictures are drawn.
    draw: DrawConfig = field(default_factory=DrawConfig)

    @property
    def offsets(self) -> list[int]:
        return [-k * self.frame_stride for k in range(self.camera_frames - 1, -1, -1)]


class RequestBuilder:
    """Builds prompts for one run; with `frames` None no pictures are made (the geometric backend)."""

    def __init__(
        self,
        config: PromptConfig,
        meta: MetaActionConfig,
        camera: CameraModel | None,
        frames: FrameReader | None,
        identity: str,
        style: str,
    ) -> None:
        self.config, self.meta, self.camera, self.frames = config, meta, camera, frames
        self.identity, self.style = identity, style

    def facts(self, sample: NavigationSample) -> TrajectoryFacts:
        return trajectory_facts(sample, self.meta)

    def _shown_offsets(self, sample: NavigationSample) -> list[int]:
        if self.frames is None:
            return []
        return [o for o in self.config.offsets if sample.frame_index + o >= 0]

    def _captions(self, sample: NavigationSample) -> list[str]:
        captions = [
            f"camera frame at t-{-o * sample.spacing_s:g} s" if o else "camera frame now (t)"
            for o in self._shown_offsets(sample)
        ]
        if self.frames is not None and self.camera is not None:
            captions.append(
                "the frame now with the past path (red), the ground-truth future path (blue) and the "
                "meta-action letters drawn on the ground"
            )
        if self.frames is not None:
            captions.append(
                "top-down sketch, 1 m grid, robot = black triangle facing up (forward): past path red, "
                "ground-truth future blue with the meta-action letters, goal = green star"
            )
        return captions

    def text(self, sample: NavigationSample, facts: TrajectoryFacts) -> str:
        return build_instruction(
            sample.history,
            sample.future,
            sample.goal,
            sample.spacing_s,
            facts,
            self._captions(sample),
            self.meta.segment_m,
        )

    def prompt_hash(self, sample: NavigationSample, text: str) -> str:
        spec = {
            "version": PROMPT_VERSION,
            "style": self.style,
            "backend": self.identity,
            "system": SYSTEM,
            "text": text,
            "pictures": None
            if self.frames is None
            else {
                "image_key": self.config.image_key,
                "offsets": self._shown_offsets(sample),
                "camera": None if self.camera is None else asdict(self.camera),
                "draw": asdict(self.config.draw),
                "format": self.config.image_format,
            },
        }
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:32]

    def prompt(self, sample: NavigationSample, facts: TrajectoryFacts, text: str) -> Prompt:
        """The request; decodes and draws the pictures (call from one thread: see FrameReader)."""
        images = []
        if self.frames is not None:
            frames = self.frames.frames(sample.index)
            pictures = list(frames)
            labels = list(facts.labels)
            if self.camera is not None:
                pictures.append(
                    draw_on_camera(
                        frames[-1],
                        sample.history,
                        sample.future,
                        labels,
                        self.camera,
                        self.meta,
                        self.config.draw,
                    )
                )
            pictures.append(
                draw_top_down(sample.history, sample.future, sample.goal, labels, self.meta, self.config.draw)
            )
            images = [PromptImage(*encode_image(p, self.config.image_format)) for p in pictures]
        return Prompt(SYSTEM, text, tuple(images), facts)
