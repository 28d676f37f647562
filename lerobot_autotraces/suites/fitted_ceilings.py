"""The suite's fitted baselines (the state and privileged ceilings): fitted on its train split at their best
validation point, once, and fitted again only when those datasets or the horizon change."""

import logging
from pathlib import Path

from ..ceilings.ceiling_fit import CeilingFitConfig, is_ceiling, load_ceiling, save_ceiling
from ..ceilings.privileged_ceiling import PRIVILEGED, fit_privileged_ceiling
from ..ceilings.state_ceiling import CEILING, fit_ceiling
from ..eval.configuration_eval import DatasetRef
from .configuration_suite import BenchmarkConfig, MethodSpec
from .evaluation_cache import dataset_fingerprint
from .suite_layout import ceilings_root

logger = logging.getLogger(__name__)
# The fitted baselines: trained on the suite's train_dataset, kept at their best validation_dataset point.
CEILINGS = (CEILING, PRIVILEGED)


def fitted_ceiling(method: MethodSpec, cfg: BenchmarkConfig) -> Path:
    """OUT/ceilings/<method>/: its ceiling fitted on the suite's train split at the best validation point,
    which evaluation and closed loop both use; fitted again only when those datasets or the horizon
    changed."""
    folder = ceilings_root(cfg) / method.name
    fitted_on = {**ceiling_data(cfg), "horizon": max(method.horizons or cfg.horizons)}
    if is_ceiling(folder) and load_ceiling(folder).fit.get("fitted_on") == fitted_on:
        return folder
    train, val = (
        DatasetRef(root=d.root, repo_id=d.repo_id) for d in (cfg.train_dataset, cfg.validation_dataset)
    )
    fit = fit_privileged_ceiling if method.baseline == PRIVILEGED else fit_ceiling
    ceiling = fit(train, val, fitted_on["horizon"], CeilingFitConfig(), method.name)
    ceiling.fit["fitted_on"] = fitted_on
    save_ceiling(folder, ceiling)
    logger.info("%s: fitted on %d train samples", method.name, ceiling.fit["train_samples"])
    return folder


def ceiling_data(cfg: BenchmarkConfig) -> dict:
    """The datasets a ceiling is fitted on, as its evaluation key records them."""
    return {
        role: {"root": str(Path(d.root).resolve()), "fingerprint": dataset_fingerprint(Path(d.root))}
        for role, d in (("train", cfg.train_dataset), ("validation", cfg.validation_dataset))
    }
