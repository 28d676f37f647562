"""Every shipped lerobot-train config parses into LeRobot's training config with the AutoTraces policy."""

from pathlib import Path

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_policy_autotraces  # noqa: F401  (registers the policy type)
from lerobot_autotraces.suites.closed_loop_suite import ClosedLoopSpec, check_closed_loop_spec

CONFIGS = sorted((Path(__file__).parents[1] / "configs" / "train").glob("*.json"))
# The paper's rates for the 7B recipes; the CPU stage 2 uses the demo's short-budget rate.
LEARNING_RATES = {
    "stage1_llava_next_video_7b.json": 2e-5,
    "stage2_llava_next_video_7b.json": 2e-4,
    "stage1_smollm2_cpu.json": 2e-5,
    "stage2_smollm2_cpu.json": 1e-3,
}


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_train_config_parses(path):
    cfg = draccus.parse(TrainPipelineConfig, config_path=path, args=["--dataset.repo_id=local/x"])
    assert cfg.policy.type == "autotraces"
    assert cfg.policy.stage in (1, 2)
    assert cfg.policy.learning_rate == LEARNING_RATES[path.name]


SUITES = sorted((Path(__file__).parents[1] / "configs" / "benchmark").glob("*.yaml"))


@pytest.mark.parametrize("path", SUITES, ids=[p.name for p in SUITES])
def test_benchmark_suite_parses_and_refers_only_to_its_own_methods(path):
    from lerobot_autotraces.suites.configuration_suite import BenchmarkConfig
    from lerobot_autotraces.suites.training_runs import CHECKPOINT_REF

    cfg = draccus.parse(BenchmarkConfig, config_path=path, args=[])
    names = [m.name for m in cfg.methods]
    assert len(set(names)) == len(names)
    evaluated = {m.name for m in cfg.methods if m.evaluate}
    for claim in cfg.claims:
        assert {claim.better, claim.worse} <= evaluated, claim
    for k, method in enumerate(cfg.methods):
        for arg in method.train_args:
            for ref in CHECKPOINT_REF.findall(arg):
                assert ref in names[:k], f"{method.name} starts from {ref}, which is not trained before it"
    if cfg.closed_loop is not None:
        check_closed_loop_spec(
            cfg.closed_loop,
            [m.name for m in cfg.methods if m.evaluate and m.baseline is None],
            cfg.closed_loop_families(),
        )


def test_a_closed_loop_section_naming_an_untrained_method_is_refused():
    spec = ClosedLoopSpec(methods=["autotraces-point", "goal_line"])
    with pytest.raises(ValueError, match="goal_line"):
        check_closed_loop_spec(spec, ["autotraces-point"])
    with pytest.raises(ValueError, match="teleport"):
        check_closed_loop_spec(ClosedLoopSpec(references=["teleport"]), ["autotraces-point"])
    with pytest.raises(ValueError, match="runs nothing"):
        check_closed_loop_spec(ClosedLoopSpec(methods=[], references=[]), ["autotraces-point"])
    # [] runs the references alone: a trained method is then no run to compare with.
    trained = ["autotraces-point"]
    check_closed_loop_spec(ClosedLoopSpec(methods=[], compare_to="expert"), trained)
    with pytest.raises(ValueError, match="compare_to='autotraces-point'"):
        check_closed_loop_spec(ClosedLoopSpec(methods=[], compare_to="autotraces-point"), trained)


def test_the_7b_recipes_train_in_4_bits_as_the_paper():
    for name in ("stage1_llava_next_video_7b.json", "stage2_llava_next_video_7b.json"):
        cfg = draccus.parse(
            TrainPipelineConfig,
            config_path=Path(__file__).parents[1] / "configs" / "train" / name,
            args=["--dataset.repo_id=local/x"],
        )
        assert cfg.policy.load_in_4bit and cfg.policy.dtype == "bfloat16"
