"""The embedded default's vision tower, pretrained on the synthetic world's renderings and then frozen.

A tower trained from scratch on a few hundred frames sees nothing (the policy ties constant velocity);
the paper's backbone sees through a tower pretrained on web-scale images and kept frozen. Offline, the
equivalent is to pretrain on what the renderer knows: for each of `COLUMNS` directions across the part of
the frame the tower sees, the free distance along that ray to the first obstacle or person, and whether
that first thing is a person. The tower, projector and pooling are trained exactly as the language model
reads them (`Backbone.frame_embeds`), through a linear probe on the pooled tokens of one frame.

Only the training families (never `office`) and a corpus seed that no suite or demo uses; scenes whose seed
could be a closed-loop seed (small integers) are skipped. Deterministic for a seed; cached.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ..dataset_contract import IMAGE_SHAPE, crop_and_resize
from ..world.configuration_world import format_camera
from ..world.render import Renderer
from ..world.scenes import Scene, make_scene

logger = logging.getLogger(__name__)

# Scene families the tower learns from: `office` is the held-out family of every suite.
PRETRAINING_FAMILIES = ("corridor", "plaza", "street")
# Closed-loop episodes use small integer scene seeds; corpus scenes use 32-bit hashes of (seed, index).
FIRST_PRETRAINING_SCENE_SEED = 3_000_000_000
# Rays across the visible part of the frame, and the range beyond which free space is not told apart.
COLUMNS = 12
MAX_RANGE_M = 8.0
PERSON_WEIGHT = 4.0
# (raw format, robot) pairs whose cameras the tower sees, as converted data and the environment show them.
CAMERAS = (("scand", "spot"), ("scand", "jackal"), ("recon", "jackal"), ("gnm", "jackal"))
# Render size per raw format: the native aspect at a size the contract's 160x120 frame is resized from.
RENDER_SIZE = {"scand": (320, 180), "recon": (213, 160), "gnm": (160, 120)}


@dataclass(frozen=True)
class VisionPretrainingConfig:
    """What the pretraining corpus holds and how long the tower trains on it."""

    # Scenes drawn per family.
    scenes_per_family: int = 30
    # Camera poses rendered per scene (along its route, with offsets and turns).
    poses_per_scene: int = 40
    # Passes over the rendered frames.
    epochs: int = 8
    # Frames per optimiser step.
    batch_size: int = 64
    # AdamW learning rate (cosine decay to 0).
    learning_rate: float = 1e-3
    # Share of the frames held out to report the probe's validation error.
    validation_fraction: float = 0.1
    # Seeds the scenes, poses and initial probe.
    seed: int = 0


def settings_key(cfg: VisionPretrainingConfig) -> str:
    """The settings as one folder-name part (`30-40-8-64-0p001-0p1-0`): what a cache folder is keyed by."""
    return "-".join(str(v) for v in asdict(cfg).values()).replace(".", "p")


def visible_column_angles(raw_format: str, robot: str, crop_width: float) -> np.ndarray:
    """Ray angles (left positive) of `COLUMNS` column centres of the contract frame's central `crop_width`
    pixels (what the backbone's processor keeps of the 160-wide frame)."""
    camera = format_camera(raw_format, robot, RENDER_SIZE[raw_format])
    stored_width = min(camera.width, camera.height * 4 / 3)  # the converter's 4:3 centre crop
    focal = camera.focal_px * IMAGE_SHAPE[1] / stored_width
    centre = IMAGE_SHAPE[1] / 2
    columns = centre - crop_width / 2 + (np.arange(COLUMNS) + 0.5) * crop_width / COLUMNS
    return np.arctan2(centre - columns, focal)


def free_space(
    scene: Scene, pose: np.ndarray, angles: np.ndarray, people: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per ray: distance (m, capped at MAX_RANGE_M) to the first obstacle or person, and whether a person.

    Obstacles only, not the walkable bounds: open scenes have no visible edge there.
    """
    field = scene.obstacle_field
    origin = np.asarray(pose[:2], np.float64)
    heading = pose[2] + angles
    direction = np.stack([np.cos(heading), np.sin(heading)], -1)
    distance = np.zeros(len(angles))
    if field.count:
        for _ in range(48):  # sphere tracing on the obstacles' signed distance
            signed = field.distances(origin + distance[:, None] * direction)[0].min(axis=1)
            distance = np.minimum(distance + np.maximum(signed, 0.02), MAX_RANGE_M)
            if np.all((signed < 0.03) | (distance >= MAX_RANGE_M)):
                break
    else:
        distance[:] = MAX_RANGE_M
    person = np.zeros(len(angles), dtype=bool)
    for centre, radius in zip(people, radii, strict=True):
        rel = np.asarray(centre) - origin
        along = direction @ rel
        miss2 = rel @ rel - along**2
        hit = (along > 0) & (miss2 < radius**2)
        entry = along - np.sqrt(np.maximum(radius**2 - miss2, 0.0))
        closer = hit & (entry < distance) & (entry > 0)
        distance = np.where(closer, entry, distance)
        person |= closer
    return distance, person


def _route(scene: Scene) -> np.ndarray:
    return np.array([scene.robot_start[:2], *scene.robot_goals], np.float64)


def _sample_view(scene: Scene, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A robot pose near the scene's route (sometimes turned towards obstacles) and where its people are."""
    route = _route(scene)
    leg = int(rng.integers(len(route) - 1))
    point = route[leg] + rng.uniform() * (route[leg + 1] - route[leg])
    along = math.atan2(*(route[leg + 1] - route[leg])[::-1])
    field = scene.obstacle_field
    for _ in range(20):
        candidate = point + rng.normal(0.0, 1.0, 2)
        if field.clearance(candidate[None])[0] > 0.45:
            point = candidate
            break
    yaw = along + rng.normal(0.0, 0.6) if rng.uniform() < 0.8 else rng.uniform(-math.pi, math.pi)
    walkers = scene.pedestrians
    fractions = rng.uniform(size=len(walkers))
    people = np.array(
        [
            np.asarray(p.start) + f * (np.asarray(p.goal) - np.asarray(p.start))
            for p, f in zip(walkers, fractions, strict=True)
        ]
    ).reshape(-1, 2)
    headings = np.array([math.atan2(*(np.asarray(p.goal) - np.asarray(p.start))[::-1]) for p in walkers])
    headings = np.where(rng.uniform(size=len(walkers)) < 0.5, headings, headings + math.pi)
    return np.array([*point, yaw]), people, headings


def render_corpus(cfg: VisionPretrainingConfig, crop_width: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 120, 160, 3) contract frames and (N, COLUMNS, 2) targets: log free distance, person flag."""
    rng = np.random.default_rng(cfg.seed)
    frames, targets = [], []
    total = cfg.scenes_per_family * len(PRETRAINING_FAMILIES)
    for index in tqdm(range(total), desc="Rendering the vision pretraining corpus", unit="scene"):
        family = PRETRAINING_FAMILIES[index % len(PRETRAINING_FAMILIES)]
        scene = make_scene(family, FIRST_PRETRAINING_SCENE_SEED + 1000 * cfg.seed + index)
        radii = np.array([p.radius for p in scene.pedestrians])
        raw_format, robot = CAMERAS[index % len(CAMERAS)]
        renderer = Renderer(scene, format_camera(raw_format, robot, RENDER_SIZE[raw_format]))
        angles = visible_column_angles(raw_format, robot, crop_width)
        for _ in range(cfg.poses_per_scene):
            pose, people, headings = _sample_view(scene, rng)
            image = renderer.render(pose, people, headings)
            frames.append(crop_and_resize(image, IMAGE_SHAPE[1], IMAGE_SHAPE[0]))
            # The camera sits a little ahead of the robot's centre; rays start there.
            ahead = renderer.camera.forward_m * np.array([math.cos(pose[2]), math.sin(pose[2])])
            distance, person = free_space(scene, pose + [*ahead, 0.0], angles, people, radii)
            targets.append(np.stack([np.log(np.maximum(distance, 0.05)), person.astype(np.float64)], -1))
    return np.stack(frames), np.stack(targets).astype(np.float32)


class _Probe(nn.Module):
    """A linear read-out of one frame's pooled tokens: everything must be there for the LLM to read."""

    def __init__(self, tokens: int, width: int):
        super().__init__()
        self.linear = nn.Linear(tokens * width, COLUMNS * 2)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.linear(features.flatten(1)).reshape(-1, COLUMNS, 2)


def probe_loss(output: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    depth = (output[..., 0] - target[..., 0]).abs().mean()
    # A person is the first thing along ~6 % of the rays: weighted up, or never predicting one is optimal.
    weight = torch.tensor(PERSON_WEIGHT, device=output.device)
    person = nn.functional.binary_cross_entropy_with_logits(output[..., 1], target[..., 1], pos_weight=weight)
    return depth + person, depth, person


@torch.no_grad()
def _match_token_scale(backbone, features: torch.Tensor) -> float:
    """Scale the projector's last layer so a video token's norm is a text token embedding's (the pooling
    after it is linear): inputs far off the embeddings' scale are what a language model learns to ignore."""
    token_norm = backbone.embed(torch.arange(min(4096, backbone.model.config.text_config.vocab_size))).norm(
        dim=-1
    )
    ratio = float(token_norm.mean() / features.norm(dim=-1).mean())
    last = backbone.model.model.multi_modal_projector.linear_2
    last.weight.mul_(ratio)
    last.bias.mul_(ratio)
    return ratio


def split_corpus(frames: int, cfg: VisionPretrainingConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(train, validation) frame indices: a seeded `validation_fraction` held out."""
    order = torch.randperm(frames, generator=torch.Generator().manual_seed(cfg.seed))
    n_val = max(1, int(frames * cfg.validation_fraction))
    return order[n_val:], order[:n_val]


def fit_on_corpus(
    batch_loss: Callable[[torch.Tensor], torch.Tensor],
    parameters: list[nn.Parameter],
    train: torch.Tensor,
    cfg: VisionPretrainingConfig,
    validate: Callable[[], dict[str, float]],
    desc: str,
) -> None:
    """AdamW with cosine decay to 0 over `cfg.epochs` seeded shuffles of `train`, in batches of
    `cfg.batch_size` (`batch_loss(indices)`); the validation numbers after each epoch go on the bar."""
    optimizer = torch.optim.AdamW(parameters, lr=cfg.learning_rate, weight_decay=0.01)
    steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: 0.5 * (1 + math.cos(math.pi * s / steps))
    )
    progress = tqdm(range(steps), desc=desc, unit="step")
    generator = torch.Generator().manual_seed(cfg.seed + 1)
    for epoch in range(cfg.epochs):
        shuffled = train[torch.randperm(len(train), generator=generator)]
        for start in range(0, len(shuffled), cfg.batch_size):
            loss = batch_loss(shuffled[start : start + cfg.batch_size])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            schedule.step()
            progress.update(1)
        progress.set_postfix(epoch=epoch + 1, **{k: round(v, 3) for k, v in validate().items()})
    progress.close()


def pretrain_vision(backbone, cfg: VisionPretrainingConfig) -> dict:
    """Train `backbone`'s vision tower, projector and pooling in place; returns the validation report."""
    started = time.time()
    processor = backbone.processor.video_processor
    # The processor resizes the frame's short side to the tower's input and centre-crops the long one.
    crop = processor.crop_size
    crop_width = min(IMAGE_SHAPE[1], IMAGE_SHAPE[0] * crop.width / crop.height)
    frames, targets = render_corpus(cfg, crop_width)
    pixels = processor(
        videos=[torch.from_numpy(f).permute(2, 0, 1)[None] for f in frames], return_tensors="pt"
    )
    pixels = pixels["pixel_values_videos"]  # (N, 1, C, H, W)
    targets_t = torch.from_numpy(targets)
    train, val = split_corpus(len(frames), cfg)
    params = backbone.vision_parameters
    for p in params:
        p.requires_grad_(True)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        probe = _Probe(backbone.tokens_per_frame, backbone.hidden_size)
    for module in backbone.vision_modules:
        module.train()

    def features(index: torch.Tensor) -> torch.Tensor:
        return backbone.frame_embeds(pixels[index])[:, 0]

    def validate() -> dict[str, float]:
        with torch.no_grad():
            outputs = torch.cat([probe(features(val[i : i + 256])) for i in range(0, len(val), 256)])
        _, depth, person = probe_loss(outputs, targets_t[val])
        found = outputs[..., 1] > 0
        truth = targets_t[val][..., 1] > 0.5
        recall = (found & truth).sum() / truth.sum().clamp(min=1)
        precision = (found & truth).sum() / found.sum().clamp(min=1)
        return {
            "log_depth_l1": float(depth),
            "person_bce": float(person),
            "person_recall": float(recall),
            "person_precision": float(precision),
        }

    baseline = (targets_t[val][..., 0] - targets_t[train][..., 0].median()).abs().mean()
    fit_on_corpus(
        lambda batch: probe_loss(probe(features(batch)), targets_t[batch])[0],
        [*params, *probe.parameters()],
        train,
        cfg,
        validate,
        "Pretraining the vision tower",
    )
    for module in backbone.vision_modules:
        module.eval()
    for p in params:
        p.requires_grad_(False)
    validation = validate()
    scale = _match_token_scale(backbone, features(val[:256]))
    report = {
        "config": asdict(cfg),
        "frames": len(frames),
        "validation": validation,
        "validation_log_depth_l1_of_the_median": float(baseline),
        "families": list(PRETRAINING_FAMILIES),
        "projector_output_scaled_by": scale,
        "seconds": round(time.time() - started, 1),
    }
    logger.info("Vision tower pretrained: %s", json.dumps(report["validation"]))
    return report
