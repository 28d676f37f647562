"""What the policy checks of a dataset's navigation metadata (written by the converters)."""

import json
import logging
from pathlib import Path
from typing import Any

from .configuration_autotraces import AutoTracesConfig

logger = logging.getLogger(__name__)

# Written by the converters next to LeRobot's own meta/info.json.
NAVIGATION_METADATA = Path("meta") / "navigation.json"


def read_navigation_metadata(root: str | Path) -> dict[str, Any] | None:
    """The converters' record of history length, waypoint spacing, goal horizon, source and frames."""
    path = Path(root) / NAVIGATION_METADATA
    if not path.is_file():
        return None
    return json.loads(path.read_text())


def apply_dataset_metadata(config: AutoTracesConfig, dataset_meta: Any | None) -> None:
    """Fill the dataset's frame rate into the config and check the converters' metadata against it."""
    if dataset_meta is None:
        return
    config.dataset_fps = float(dataset_meta.fps)
    navigation = read_navigation_metadata(dataset_meta.root) if getattr(dataset_meta, "root", None) else None
    if navigation is None:
        logger.warning(
            "Dataset %s has no %s: taking history_length=%d from observation.state and one waypoint "
            "every %.3g s from its fps.",
            getattr(dataset_meta, "repo_id", "?"),
            NAVIGATION_METADATA,
            config.history_length,
            1.0 / config.dataset_fps,
        )
        return
    history = navigation.get("history_length")
    if history is not None and int(history) != config.history_length:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says history_length={history}, but observation.state "
            f"holds {config.history_length} past waypoints."
        )
    spacing = navigation.get("waypoint_spacing_s")
    if spacing is not None and abs(float(spacing) * config.dataset_fps - 1.0) > 1e-6:
        raise ValueError(
            f"The dataset's {NAVIGATION_METADATA} says waypoint_spacing_s={spacing}, but its fps is "
            f"{config.dataset_fps}: the contract stores one waypoint per frame."
        )
