"""Malformed input, command by command: each `autotraces-*` command refuses it with exactly one line
`autotraces-X: <what is wrong>` on stderr and exit status 2 (no traceback), and leaves nothing that looks
like a finished result (no metrics.json, no conversion report, no published split).

One table, `CASES`: the command, how the bad input is made, what the line must say and which outputs must
not exist. Commands run in this process (as `main(args)`) on tiny inputs, so each case takes seconds.
"""

import json
import re
import shutil
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from conversion import convert as convert_module
from conversion import datatrove_pipeline
from conversion.convert import ConvertConfig
from conversion.errors import ConversionError
from conversion.merge import check_navigation_matches
from lerobot_autotraces.cot import annotate
from lerobot_autotraces.dataset_contract import EPISODE_SOURCES, NAVIGATION_METADATA
from lerobot_autotraces.eval import evaluate
from lerobot_autotraces.suites import benchmark
from lerobot_autotraces.world import export
from lerobot_autotraces.world.raw_writers import write_gnm_folder
from lerobot_autotraces.world.sample_data import main as sample_data_main
from tests.fixtures import build

MAINS = {
    "autotraces-eval": evaluate.main,
    "autotraces-convert": convert_module.main,
    "autotraces-benchmark": benchmark.main,
    "autotraces-annotate": annotate.main,
    "autotraces-world": export.main,
    "autotraces-sample-data": sample_data_main,
}
# What autotraces-eval is given on the sample dataset besides the bad input: a baseline, few samples.
OPEN_LOOP = [
    "--baseline=constant_velocity",
    "--max_samples=2",
    "--sensitivity_samples=0",
    "--bootstrap_resamples=0",
]
CLOSED_LOOP = ["--baseline=straight_to_goal", "--closed_loop.episodes=1", "--closed_loop.episode_time_s=2"]
# A conversion of the tiny GNM recordings below: every recording in train, short segments kept.
CONVERT = [
    "--source=gnm",
    "--use_videos=false",
    "--test_fraction=0",
    "--val_fraction=0",
    "--min_segment_frames=3",
]


@dataclass
class Inputs:
    """Builds the inputs of one case in its own folder; the shared tiny inputs come from fixtures."""

    tmp: Path
    request: pytest.FixtureRequest

    def dataset(self, navigation: object = None, raw: str | None = None, sources: str | None = None) -> Path:
        """A copy of the sample dataset, its meta/navigation.json replaced by `raw` text or edited with the
        `navigation` dict's fields, its meta/episode_sources.jsonl written as `sources`."""
        root = self.tmp / "dataset"
        shutil.copytree(self.request.getfixturevalue("sample_dataset_root"), root)
        if sources is not None:
            (root / EPISODE_SOURCES).write_text(sources)
        path = root / NAVIGATION_METADATA
        if raw is not None:
            path.write_text(raw)
        elif navigation is not None:
            path.write_text(json.dumps({**json.loads(path.read_text()), **navigation}))
        return root

    def checkpoint(
        self,
        weights: bytes | None = None,
        config: dict | None = None,
        raw: str | None = None,
        stats: bytes | None = None,
    ) -> Path:
        """A copy of the tiny AutoTraces checkpoint: `weights` replaces model.safetensors, `stats` the
        preprocessor's normalisation statistics, `config` edits config.json's fields, `raw` replaces it."""
        root = self.tmp / "checkpoint"
        shutil.copytree(self.request.getfixturevalue("tiny_checkpoint"), root)
        if weights is not None:
            (root / "model.safetensors").write_bytes(weights)
        if config is not None:
            (root / "config.json").write_text(
                json.dumps({**json.loads((root / "config.json").read_text()), **config})
            )
        if raw is not None:
            (root / "config.json").write_text(raw)
        if stats is not None:
            (table,) = root.glob("policy_preprocessor_*.safetensors")
            table.write_bytes(stats)
        return root

    def file(self, name: str = "a_file") -> Path:
        path = self.tmp / name
        path.write_text("not a folder\n")
        return path

    def work_folder(self) -> Path:
        """A copy of an interrupted `--executor=datatrove` work folder (one of two recordings done)."""
        work = self.tmp / "work"
        shutil.copytree(self.request.getfixturevalue("interrupted_work"), work)
        return work

    @property
    def raw(self) -> Path:
        return self.request.getfixturevalue("gnm_recordings")


def safetensors_file(header: dict, data: bytes = b"") -> bytes:
    """A safetensors file by hand: 8-byte little-endian header length, the JSON header, the data."""
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + data


HUGE_TENSOR = {"weight": {"dtype": "F32", "shape": [3_000_000_000], "data_offsets": [0, 12_000_000_000]}}
SHAPE_NOT_OFFSETS = {"weight": {"dtype": "F32", "shape": [3_000_000_000], "data_offsets": [0, 16]}}


@dataclass
class Case:
    id: str
    command: str
    # (inputs, out) -> the command's arguments; `out` is the case's output folder.
    args: Callable[[Inputs, Path], list[str]]
    # A regular expression the refusal line (after `autotraces-X: `) must match.
    says: str
    # Outputs, relative to `out`, that must not exist afterwards (a finished-looking result).
    absent: tuple[str, ...] = ("metrics.json",)


def _eval_dataset(**edit) -> Callable[[Inputs, Path], list[str]]:
    return lambda i, out: [*OPEN_LOOP, f"--dataset.root={i.dataset(**edit)}", f"--output_dir={out}"]


def _eval_checkpoint(**edit) -> Callable[[Inputs, Path], list[str]]:
    return lambda i, out: [
        f"--policy.path={i.checkpoint(**edit)}",
        f"--dataset.root={i.dataset()}",
        f"--output_dir={out}",
        "--max_samples=2",
        "--sensitivity_samples=0",
    ]


def _resume_edited(i: Inputs, out: Path, edit: Callable[[Path], None], *extra: str) -> list[str]:
    work = i.work_folder()
    edit(work / datatrove_pipeline.SETTINGS_FILE)
    return [
        *CONVERT,
        f"--raw_dir={i.raw}",
        f"--output_dir={out}",
        "--executor=datatrove",
        f"--work_dir={work}",
        *extra,
    ]


def _edit_history(settings: Path) -> None:
    settings.write_text(json.dumps({**json.loads(settings.read_text()), "history": 4}))


CONVERSION_OUTPUTS = ("conversion_report.json", "train")
CASES = [
    # autotraces-eval: the dataset's meta/navigation.json (read by evaluation and training alike).
    Case(
        "navigation-not-json",
        "autotraces-eval",
        _eval_dataset(raw="{history_length: 8"),
        r"navigation\.json is not valid JSON",
    ),
    Case("navigation-empty", "autotraces-eval", _eval_dataset(raw=""), r"navigation\.json is empty"),
    Case(
        "episode-sources-not-json",
        "autotraces-eval",
        _eval_dataset(sources='{"episode_index": 0, "recording": "a"}\n{"episode_index": 1,\n'),
        r"episode_sources\.jsonl, line 2: not JSON",
    ),
    Case(
        "episode-sources-no-index",
        "autotraces-eval",
        _eval_dataset(sources='{"recording": "a"}\n'),
        r"episode_sources\.jsonl, line 1: not an object with a whole `episode_index`",
    ),
    Case(
        "navigation-a-list",
        "autotraces-eval",
        _eval_dataset(raw="[8, 1.0]"),
        r"navigation\.json holds a JSON list, not an object",
    ),
    Case(
        "navigation-camera-string",
        "autotraces-eval",
        _eval_dataset(
            navigation={"camera": {"fx": "eighty", "fy": 80.0, "cx": 80.0, "cy": 60.0, "height_m": 0.5}}
        ),
        r"camera\.fx is 'eighty', not a finite number",
    ),
    Case(
        "navigation-history-a-string",
        "autotraces-eval",
        _eval_dataset(navigation={"history_length": "8"}),
        r"history_length is '8', not a whole number",
    ),
    Case(
        "navigation-contradicts-state",
        "autotraces-eval",
        _eval_dataset(navigation={"history_length": 4}),
        r"navigation\.json says history_length=4, but 'observation\.state' holds 18 values",
    ),
    # autotraces-eval: options.
    Case(
        "output-dir-a-file",
        "autotraces-eval",
        lambda i, out: [*OPEN_LOOP, f"--dataset.root={i.dataset()}", f"--output_dir={i.file()}"],
        r"--output_dir=.*a_file is a file, not a folder",
    ),
    Case(
        "batch-size-0",
        "autotraces-eval",
        lambda i, out: [*OPEN_LOOP, f"--dataset.root={i.dataset()}", f"--output_dir={out}", "--batch_size=0"],
        r"--batch_size must be a whole number in \[1, 4096\], got 0\.",
    ),
    Case(
        "max-samples-0",
        "autotraces-eval",
        lambda i, out: [
            *OPEN_LOOP,
            f"--dataset.root={i.dataset()}",
            f"--output_dir={out}",
            "--max_samples=0",
        ],
        r"--max_samples must be a whole number in \[1, .*\], got 0\.",
    ),
    Case(
        "confidence-above-1",
        "autotraces-eval",
        lambda i, out: [
            *OPEN_LOOP,
            f"--dataset.root={i.dataset()}",
            f"--output_dir={out}",
            "--confidence=1.5",
        ],
        r"--confidence=1\.5: give a level in \(0, 1\)",
    ),
    Case(
        "closed-loop-not-a-section",
        "autotraces-eval",
        lambda i, out: ["--baseline=straight_to_goal", "--closed_loop=true", f"--output_dir={out}"],
        r"--closed_loop: ClosedLoopConfig is a section: give its fields, --closed_loop\.FIELD=VALUE",
    ),
    Case(
        "closed-loop-unknown-task",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.task=moon", f"--output_dir={out}"],
        r"--closed_loop\.task='moon' is not a scene family",
    ),
    Case(
        "closed-loop-negative-seed",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.seed=-1", f"--output_dir={out}"],
        r"--closed_loop\.seed must be a whole number in \[0, .*\], got -1\.",
    ),
    Case(
        "closed-loop-batch-0",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.batch_size=0", f"--output_dir={out}"],
        r"--closed_loop\.batch_size must be a whole number in \[1, 256\], got 0\.",
    ),
    Case(
        "closed-loop-time-limit-1e9",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.episode_time_s=1e9", f"--output_dir={out}"],
        r"--closed_loop\.episode_time_s must be a number in \(0, 3600\], got 1000000000\.0",
    ),
    Case(
        "closed-loop-time-limit-nan",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.episode_time_s=nan", f"--output_dir={out}"],
        r"--closed_loop\.episode_time_s must be a number in \(0, 3600\], got nan",
    ),
    Case(
        "closed-loop-time-limit-0",
        "autotraces-eval",
        lambda i, out: [*CLOSED_LOOP, "--closed_loop.episode_time_s=0", f"--output_dir={out}"],
        r"--closed_loop\.episode_time_s must be a number in \(0, 3600\]",
    ),
    # autotraces-eval --policy.path: checkpoint folders, backbones and weight files.
    Case(
        "policy-path-missing",
        "autotraces-eval",
        lambda i, out: [
            f"--policy.path={i.tmp / 'no' / 'such' / 'checkpoint'}",
            f"--dataset.root={i.dataset()}",
            f"--output_dir={out}",
        ],
        r"no such checkpoint folder",
    ),
    Case(
        "policy-path-a-file",
        "autotraces-eval",
        lambda i, out: [f"--policy.path={i.file()}", f"--dataset.root={i.dataset()}", f"--output_dir={out}"],
        r"is a file, not a checkpoint folder",
    ),
    Case(
        "checkpoint-config-not-json",
        "autotraces-eval",
        _eval_checkpoint(raw="{type: autotraces"),
        r"cannot read checkpoint config .*config\.json",
    ),
    Case(
        "backbone-path-missing",
        "autotraces-eval",
        _eval_checkpoint(config={"backbone": "/no/such/backbone"}),
        r"its backbone '/no/such/backbone' cannot be loaded: .*unknown backbone",
    ),
    Case(
        "backbone-folder-without-model",
        "autotraces-eval",
        lambda i, out: [
            f"--policy.path={i.checkpoint(config={'backbone': str(i.tmp)})}",
            f"--dataset.root={i.dataset()}",
            f"--output_dir={out}",
        ],
        r"its backbone '.*' cannot be loaded",
    ),
    Case(
        "weights-truncated",
        "autotraces-eval",
        _eval_checkpoint(weights=safetensors_file(HUGE_TENSOR)[:40]),
        r"model\.safetensors \(40 bytes\) claim a header of \d+ bytes, past the file's end",
    ),
    Case(
        "weights-empty",
        "autotraces-eval",
        _eval_checkpoint(weights=b""),
        r"model\.safetensors \(0 bytes\) are too short for a safetensors header",
    ),
    Case(
        "weights-header-too-large",
        "autotraces-eval",
        _eval_checkpoint(weights=struct.pack("<Q", 2**40) + b"{}"),
        r"claim a header of 1099511627776 bytes, more than the 100000000",
    ),
    Case(
        "weights-claim-12-GB",
        "autotraces-eval",
        _eval_checkpoint(weights=safetensors_file(HUGE_TENSOR, bytes(16))),
        r"tensor 'weight' claims bytes 0\.\.12000000000 of the data, but the file holds 16 bytes",
    ),
    Case(
        "weights-shape-disagrees-with-offsets",
        "autotraces-eval",
        _eval_checkpoint(weights=safetensors_file(SHAPE_NOT_OFFSETS, bytes(16))),
        r"tensor 'weight' is F32 of shape \[3000000000\] \(12000000000 bytes\), but its data_offsets "
        r"\[0, 16\] hold 16",
    ),
    Case(
        "preprocessor-statistics-not-safetensors",
        "autotraces-eval",
        _eval_checkpoint(stats=b"not a safetensors file at all, but longer than eight bytes"),
        r"policy_preprocessor_.*\.safetensors \(\d+ bytes\) claim a header of \d+ bytes, more than",
    ),
    Case(
        "weights-header-not-json",
        "autotraces-eval",
        _eval_checkpoint(weights=struct.pack("<Q", 5) + b"{oops" + bytes(8)),
        r"have a header that is not JSON",
    ),
    # autotraces-convert.
    Case(
        "convert-output-dir-a-file",
        "autotraces-convert",
        lambda i, out: [*CONVERT, f"--raw_dir={i.raw}", f"--output_dir={i.file()}"],
        r"--output_dir=.*a_file is a file, not a folder",
        CONVERSION_OUTPUTS,
    ),
    Case(
        "convert-negative-seed",
        "autotraces-convert",
        lambda i, out: [*CONVERT, f"--raw_dir={i.raw}", f"--output_dir={out}", "--seed=-1"],
        r"--seed must be a whole number in \[0, .*\], got -1\.",
        CONVERSION_OUTPUTS,
    ),
    Case(
        "work-folder-settings-not-json",
        "autotraces-convert",
        lambda i, out: _resume_edited(i, out, lambda path: path.write_text('{"history": 8')),
        r"settings\.json is not a JSON object .* delete that folder to start over",
        CONVERSION_OUTPUTS,
    ),
    Case(
        "work-folder-settings-edited-to-another-history",
        "autotraces-convert",
        lambda i, out: _resume_edited(i, out, _edit_history, "--history=4"),
        r"was made with other settings: 'observation\.state' shape \[18\] \(this run: \[10\]\)",
        CONVERSION_OUTPUTS,
    ),
    # autotraces-benchmark: a suite file.
    Case(
        "suite-unknown-key",
        "autotraces-benchmark",
        lambda i, out: [f"--config_path={_suite(i.tmp, out, 'epochs: 3')}"],
        r"The fields `epochs` are not valid for BenchmarkConfig",
        ("benchmark.json", "runs"),
    ),
    Case(
        "suite-unknown-key-in-a-section",
        "autotraces-benchmark",
        lambda i, out: [f"--config_path={_suite(i.tmp, out, 'closed_loop:\n  episods: 3')}"],
        r"--closed_loop: .*The fields `episods` are not valid for ClosedLoopSpec",
        ("benchmark.json", "runs"),
    ),
    # autotraces-annotate.
    Case(
        "annotate-navigation-not-json",
        "autotraces-annotate",
        lambda i, out: [f"--dataset.root={i.dataset(raw='[')}", "--backend=geometric"],
        r"navigation\.json is not valid JSON",
        (),
    ),
    Case(
        "annotate-navigation-contradicts-state",
        "autotraces-annotate",
        lambda i, out: [
            f"--dataset.root={i.dataset(navigation={'history_length': 3})}",
            "--backend=geometric",
        ],
        r"says history_length=3, but 'observation\.state' holds 18 values",
        (),
    ),
    Case(
        "annotate-retries-for-ever",
        "autotraces-annotate",
        lambda i, out: [
            f"--dataset.root={i.dataset()}",
            "--backend=openai",
            "--openai.base_url=http://127.0.0.1:9/v1",
            "--openai.max_retries=-1",
        ],
        r"openai\.max_retries must be a whole number in \[0, 100\], got -1",
        (),
    ),
    # autotraces-world and autotraces-sample-data.
    Case(
        "world-output-dir-a-file",
        "autotraces-world",
        lambda i, out: [f"--output_dir={i.file()}", "--episodes=1", "--max_duration_s=2"],
        r"--output_dir=.*a_file is a file, not a folder",
        ("world_manifest.json",),
    ),
    Case(
        "world-negative-seed",
        "autotraces-world",
        lambda i, out: [f"--output_dir={out}", "--episodes=1", "--max_duration_s=2", "--seed=-1"],
        r"--seed must be a whole number in \[0, .*\], got -1\.",
        ("world_manifest.json",),
    ),
    Case(
        "sample-data-negative-seed",
        "autotraces-sample-data",
        lambda i, out: [f"--output_dir={out}", "--episodes=1", "--frames=3", "--seed=-1"],
        r"--seed must be a whole number in \[0, .*\], got -1\.",
        ("meta",),
    ),
    Case(
        "sample-data-output-dir-a-file",
        "autotraces-sample-data",
        lambda i, out: [f"--output_dir={i.file()}", "--episodes=1", "--frames=3"],
        r"--output_dir=.*a_file is an existing file: give a new folder",
        ("meta",),
    ),
]


def _suite(tmp: Path, out: Path, extra: str) -> Path:
    path = tmp / "suite.yaml"
    path.write_text(f"name: suite\noutput_dir: {out}\n{extra}\n")
    return path


@pytest.fixture(scope="module")
def tiny_checkpoint(sample_dataset_root, tmp_path_factory) -> Path:
    """A tiny AutoTraces checkpoint (tiny backbone) saved as lerobot-train saves one."""
    root = tmp_path_factory.mktemp("checkpoint") / "pretrained_model"
    for part in build(sample_dataset_root)[:3]:
        part.save_pretrained(root)
    return root


@pytest.fixture(scope="module")
def gnm_recordings(tmp_path_factory) -> Path:
    """Two GNM trajectory folders of 12 s at 4 Hz with tiny frames: seconds to convert."""
    raw = tmp_path_factory.mktemp("gnm")
    t = np.arange(0.0, 12.0, 0.25)
    for i, turn in enumerate((0.0, 0.1)):
        yaw = turn * t
        positions = np.stack([np.cumsum(0.25 * np.cos(yaw)), np.cumsum(0.25 * np.sin(yaw))], axis=1)
        write_gnm_folder(
            raw / f"traj_{i}",
            positions,
            yaw,
            [np.full((48, 64, 3), 30 * i + k, np.uint8) for k in range(t.size)],
        )
    return raw


@pytest.fixture(scope="module")
def interrupted_work(gnm_recordings, tmp_path_factory) -> Path:
    """The work folder of a `--executor=datatrove --history=8` run that stopped after the first recording."""
    root = tmp_path_factory.mktemp("interrupted")
    work, real = root / "work", datatrove_pipeline.convert_recording
    first = sorted(p.name for p in gnm_recordings.iterdir())[0]

    def first_only(recording, shard, settings):
        if recording.name != first:
            raise RuntimeError("interrupted")
        return real(recording, shard, settings)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(datatrove_pipeline, "convert_recording", first_only)
        cfg = ConvertConfig(
            source="gnm",
            raw_dir=gnm_recordings,
            output_dir=root / "out",
            executor="datatrove",
            work_dir=work,
            use_videos=False,
            test_fraction=0.0,
            val_fraction=0.0,
            min_segment_frames=3,
        )
        with pytest.raises(ConversionError, match="rerun the same command"):
            convert_module.convert(cfg)
    assert (work / "entries" / "00000.json").is_file() and not (work / "entries" / "00001.json").exists()
    return work


def refusal_line(capsys, command: str, args: list[str]) -> str:
    """Run `command` in this process on `args`; it must exit 2 with one `command: ...` line, last, and no
    traceback (log lines before it are allowed). Returns what follows `command: `."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        MAINS[command](args)
    err = capsys.readouterr().err
    assert stop.value.code == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    lines = [line for line in err.splitlines() if line.strip()]
    ours = [line for line in lines if line.startswith(f"{command}: ")]
    assert len(ours) == 1 and lines[-1] == ours[0], err[-3000:]
    return ours[0].removeprefix(f"{command}: ")


@pytest.mark.parametrize("case", CASES, ids=[case.id for case in CASES])
def test_malformed_input_is_refused_in_one_line_with_exit_status_2(case, tmp_path, request, capsys):
    out = tmp_path / "out"
    args = case.args(Inputs(tmp_path, request), out)
    line = refusal_line(capsys, case.command, args)
    assert re.search(case.says, line), line
    for name in case.absent:
        assert not (out / name).exists(), f"{out / name} left behind"


@pytest.mark.parametrize("damage", ["truncated-shard-table", "entry-not-json"])
def test_a_damaged_work_folder_file_is_converted_again_not_merged(
    damage, gnm_recordings, tmp_path, request, capsys
):
    """A shard whose parquet was cut short (pyarrow's ArrowInvalid at every rerun, before) or a report
    entry that is not JSON: the rerun converts that recording again, saying why, and publishes."""
    work = Inputs(tmp_path, request).work_folder()
    if damage == "truncated-shard-table":
        table = next((work / "shards" / "00000" / "data").rglob("*.parquet"))
        table.write_bytes(table.read_bytes()[:200])
    else:
        (work / "entries" / "00000.json").write_text('{"status": "conv')
    out = tmp_path / "out"
    capsys.readouterr()
    convert_module.main(
        [
            *CONVERT,
            f"--raw_dir={gnm_recordings}",
            f"--output_dir={out}",
            "--executor=datatrove",
            f"--work_dir={work}",
        ]
    )
    report = json.loads((out / "conversion_report.json").read_text())
    assert report["files_converted"] == 2
    assert "Converting traj_0 again" in capsys.readouterr().err


def test_a_split_whose_navigation_contradicts_its_features_is_never_published(tmp_path):
    """The merge's own check, whatever the shards: navigation.json's history_length must give the state's
    width, its image_size the frames' shape."""
    features = {
        "observation.state": {"shape": (18,)},
        "observation.images.front": {"shape": (120, 160, 3)},
    }
    check_navigation_matches(tmp_path, features, {"history_length": 8, "image_size": "160x120"})
    with pytest.raises(
        ConversionError, match=r"'observation\.state' has shape \[18\], not \[10\] for history_length=4"
    ):
        check_navigation_matches(tmp_path, features, {"history_length": 4, "image_size": "160x120"})
    with pytest.raises(
        ConversionError, match=r"'observation\.images\.front' has shape \[120, 160, 3\], not 64x48"
    ):
        check_navigation_matches(tmp_path, features, {"history_length": 8, "image_size": "64x48"})
