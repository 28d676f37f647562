"""The configuration of `autotraces-annotate`, a leaf: imported by its runner (annotate.py) and by the
suites, never importing it."""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ..camera import CameraConfig
from ..prompting.rationale import COT_STYLE
from .backends import GeometricConfig, OpenAIConfig, TransformersConfig
from .meta_actions import MetaActionConfig
from .prompting import PromptConfig

BackendName = Literal["geometric", "openai", "transformers"]


@dataclass
class AnnotateDatasetConfig:
    # Root of the local LeRobotDataset to annotate (rewritten in place).
    root: Path
    # Dataset name for LeRobot's loader (nothing is downloaded).
    repo_id: str = "local/dataset"
    # Episodes to annotate; unset = all. Frames of other episodes keep their rationales.
    episodes: list[int] | None = None
    # Video decoder for LeRobotDataset (pyav, torchcodec); unset = LeRobot's default.
    video_backend: str | None = None


@dataclass
class AnnotateConfig:
    # The dataset to annotate.
    dataset: AnnotateDatasetConfig
    # Who writes the rationales: geometric (offline), openai (any compatible server), transformers (local).
    backend: BackendName = "geometric"
    # Language style of the rationale rows (the policy's --policy.rationale_style).
    style: str = COT_STYLE
    # Requests in flight at once (the transformers and geometric backends run one at a time).
    concurrency: int = 8
    # Folder of the cache and the report; unset = <root>/meta/cot_annotations.
    cache_dir: Path | None = None
    # Write the rationales into the dataset at the end (false: cache and report only).
    write: bool = True
    # Show a progress bar.
    progress: bool = True
    # What the VLM is shown: camera frames, future horizon, pictures.
    prompt: PromptConfig = field(default_factory=PromptConfig)
    # Curvature window and thresholds of the meta-actions.
    meta_actions: MetaActionConfig = field(default_factory=MetaActionConfig)
    # Camera model for the overlay on the camera frame.
    camera: CameraConfig = field(default_factory=CameraConfig)
    # --backend=openai: server, model, key variable, timeouts, retries.
    openai: OpenAIConfig = field(default_factory=OpenAIConfig)
    # --backend=transformers: local model.
    transformers: TransformersConfig = field(default_factory=TransformersConfig)
    # --backend=geometric: thresholds of the template rationale.
    geometric: GeometricConfig = field(default_factory=GeometricConfig)

    @property
    def resolved_cache_dir(self) -> Path:
        return self.cache_dir or Path(self.dataset.root) / "meta" / "cot_annotations"
