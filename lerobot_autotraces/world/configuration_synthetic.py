"""A suite's `synthetic:` section, a leaf: imported by the suite's config and by the runner that builds the
data (synthetic_data.py), never importing either."""

from dataclasses import dataclass


@dataclass
class SyntheticDataSpec:
    # Scene families of the training world (comma-separated); its recordings give train, val and test.
    families: str = "corridor,plaza,street"
    # Recordings of the training world.
    episodes: int = 10
    # Scene family never seen in training: its recordings are a test set of their own.
    held_out_family: str = "office"
    # Recordings of the held-out family.
    held_out_episodes: int = 3
    # Share of the training world's recordings held out as the test split.
    test_fraction: float = 0.25
    # Share of the training world's recordings held out as the validation split (recipe choices).
    val_fraction: float = 0.1
    # Seed of the world (the held-out family uses seed + 1000) and of the splits.
    seed: int = 0
    # Worker processes for the world and the converter.
    workers: int = 2
    # Write offline geometric rationales into the train split (stage 1 reads them).
    annotate: bool = True
