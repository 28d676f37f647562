"""Every setting that sizes memory or time is refused outside its documented range, in one line naming it."""

import dataclasses
from pathlib import Path

import pytest

from conversion.config import CONVERT_RANGES, ConvertConfig
from conversion.errors import ConversionError
from lerobot_autotraces.configuration_autotraces import SETTING_RANGES, AutoTracesConfig
from lerobot_autotraces.cot.backends.openai_compatible import OPENAI_SETTING_RANGES, OpenAIConfig
from lerobot_autotraces.envs.configuration_social_nav import AutoTracesSocialNavEnv
from lerobot_autotraces.envs.social_nav_env import ENV_SETTING_RANGES
from lerobot_autotraces.eval.configuration_eval import (
    CLOSED_LOOP_RANGES,
    OPEN_LOOP_RANGES,
    ClosedLoopConfig,
    EvalConfig,
)
from lerobot_autotraces.eval.evaluate import check_closed_loop_options, check_options
from lerobot_autotraces.eval.metrics import EvalError
from lerobot_autotraces.suites.closed_loop_suite import SUITE_CLOSED_LOOP_RANGES, ClosedLoopSpec
from lerobot_autotraces.suites.configuration_suite import SUITE_RANGES, BenchmarkConfig
from lerobot_autotraces.utils.setting_ranges import Range
from lerobot_autotraces.world.configuration_world import (
    SAMPLE_DATA_RANGES,
    TAKEOVER_RANGES,
    WORLD_RANGES,
    SampleDataConfig,
    TakeoverConfig,
    WorldConfig,
    WorldError,
)
from lerobot_autotraces.world.recovery import RECOVERY_RANGES, RecoverySettings

REPO = Path(__file__).resolve().parents[2]
TABLES = {
    "SETTING_RANGES": (SETTING_RANGES, AutoTracesConfig),
    "OPENAI_SETTING_RANGES": (OPENAI_SETTING_RANGES, OpenAIConfig),
    "ENV_SETTING_RANGES": (ENV_SETTING_RANGES, AutoTracesSocialNavEnv),
    "SUITE_RANGES": (SUITE_RANGES, BenchmarkConfig),
    "CLOSED_LOOP_RANGES": (CLOSED_LOOP_RANGES, ClosedLoopConfig),
    "SUITE_CLOSED_LOOP_RANGES": (SUITE_CLOSED_LOOP_RANGES, ClosedLoopSpec),
    "OPEN_LOOP_RANGES": (OPEN_LOOP_RANGES, EvalConfig),
    "SAMPLE_DATA_RANGES": (SAMPLE_DATA_RANGES, SampleDataConfig),
    "WORLD_RANGES": (WORLD_RANGES, WorldConfig),
    "RECOVERY_RANGES": (RECOVERY_RANGES, RecoverySettings),
    "TAKEOVER_RANGES": (TAKEOVER_RANGES, TakeoverConfig),
    "CONVERT_RANGES": (CONVERT_RANGES, ConvertConfig),
}


@pytest.mark.parametrize(
    ("value", "allowed", "holds"),
    [
        (4, Range(1, 64, whole=True), True),
        (4.5, Range(1, 64, whole=True), False),
        (4.0, Range(1, 64, whole=True), False),  # a count is an int, as draccus parses it
        (True, Range(0, 1), False),
        (float("nan"), Range(0, 10), False),
        (float("inf"), Range(0, 10), False),
        (0.0, Range(0, 10, low_open=True), False),
        (1e-9, Range(0, 10, low_open=True), True),
        (None, Range(1, 10), False),
        (None, Range(1, 10, optional=True), True),
        ("3", Range(1, 10), False),
    ],
)
def test_a_range_holds_only_numbers_of_its_kind_within_it(value, allowed, holds):
    assert allowed.holds(value) is holds


@pytest.mark.parametrize("table", sorted(TABLES))
def test_every_ranged_setting_is_a_field_of_its_config_and_is_documented(table):
    ranges, config = TABLES[table]
    names = {f.name for f in dataclasses.fields(config)}
    assert set(ranges) <= names, f"{table} ranges settings {sorted(set(ranges) - names)} its config lacks"
    for name, allowed in ranges.items():  # the default itself lies in the range
        field = next(f for f in dataclasses.fields(config) if f.name == name)
        if field.default is not dataclasses.MISSING:
            assert allowed.holds(field.default), (
                f"{table}: the default {name}={field.default!r} is out of range"
            )
    assert table in (REPO / "docs" / "reliability.md").read_text(), (
        f"docs/reliability.md does not list {table}"
    )


def _world(tmp_path, **changes):
    return WorldConfig(output_dir=tmp_path / "w", **changes)


def _convert(tmp_path, **changes):
    return ConvertConfig(source="scand", raw_dir=tmp_path, output_dir=tmp_path / "out", **changes)


@pytest.mark.parametrize(
    ("build", "error", "message"),
    [
        (
            lambda t: _world(t, max_duration_s=1e9),
            WorldError,
            r"--max_duration_s must be a number in \(0, 3600\]",
        ),
        (
            lambda t: _world(t, episodes=10**7),
            WorldError,
            r"--episodes must be a whole number in \[1, 100000\]",
        ),
        (
            lambda t: _world(t, workers=0),
            WorldError,
            r"--workers must be a whole number in \[1, 256\], got 0",
        ),
        (
            lambda t: _world(t, jpeg_quality=1000),
            WorldError,
            r"--jpeg_quality must be a whole number in \[1, 100\]",
        ),
        (
            lambda t: _world(t, camera_fps=float("nan")),
            WorldError,
            r"--camera_fps must be a number in \(0, 20\]",
        ),
        (
            lambda t: _world(t, image_size="100000x10"),
            WorldError,
            r"--image_size must be WIDTHxHEIGHT with sides",
        ),
        (
            lambda t: _convert(t, workers=10**6),
            ConversionError,
            r"--workers must be a whole number in \[1, 256\]",
        ),
        (
            lambda t: _convert(t, image_size="99999x120"),
            ConversionError,
            r"--image_size .* sides in \[1, 4096\]",
        ),
        (
            lambda t: _convert(t, history=1000),
            ConversionError,
            r"--history must be a whole number in \[0, 64\]",
        ),
        (lambda t: _convert(t, fps=1e9), ConversionError, r"--fps must be a number in \(0, 100\]"),
        (lambda t: _convert(t, tasks=0), ConversionError, r"--tasks must be .* \[1, 1000000\]"),
        (lambda t: _convert(t, min_segment_frames=0), ConversionError, r"--min_segment_frames must be"),
        (
            lambda t: SampleDataConfig(output_dir=t, frames=10**9),
            ValueError,
            r"--frames must be a whole number",
        ),
        (lambda t: RecoverySettings(push_duration_s=0.0), ValueError, r"recovery.push_duration_s must be"),
        (
            lambda t: OpenAIConfig(timeout_s=0),
            ValueError,
            r"openai.timeout_s must be a number in \(0, 3600\]",
        ),
        (
            lambda t: check_options(EvalConfig(horizons=[5, 1000])),
            EvalError,
            r"--horizons must be .* got 1000",
        ),
        (
            lambda t: check_options(EvalConfig(batch_size=10**6)),
            EvalError,
            r"--batch_size must be a whole number",
        ),
        (
            lambda t: check_options(EvalConfig(sensitivity_samples=-1)),
            EvalError,
            r"--sensitivity_samples must",
        ),
        (
            lambda t: check_closed_loop_options(
                EvalConfig(output_dir=str(t / "e"), closed_loop=ClosedLoopConfig(n_action_steps=0))
            ),
            EvalError,
            r"--closed_loop\.n_action_steps must be a whole number in \[1, 100\]",
        ),
        (
            lambda t: check_closed_loop_options(
                EvalConfig(output_dir=str(t / "e"), closed_loop=ClosedLoopConfig(seed=2**32 - 1, episodes=2))
            ),
            EvalError,
            r"--closed_loop\.seed must be a whole number in \[0, ",
        ),
    ],
    ids=[
        "world-duration",
        "world-episodes",
        "world-workers",
        "world-jpeg",
        "world-fps-nan",
        "world-image",
        "convert-workers",
        "convert-image",
        "convert-history",
        "convert-fps",
        "convert-tasks",
        "convert-min-segment",
        "sample-frames",
        "recovery-push",
        "openai-timeout",
        "eval-horizon",
        "eval-batch",
        "eval-sensitivity",
        "closed-loop-action-steps",
        "closed-loop-seed-past-limit",
    ],
)
def test_a_size_out_of_range_is_refused_naming_the_option_and_its_range(tmp_path, build, error, message):
    with pytest.raises(error, match=message):
        build(tmp_path)
    assert not any(tmp_path.iterdir())  # refused before anything was written
