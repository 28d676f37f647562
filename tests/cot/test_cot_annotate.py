"""autotraces-annotate end to end against a real local chat-completions server with injected faults."""

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_autotraces.cot.annotate import main, run
from lerobot_autotraces.cot.backends import GeometricConfig, OpenAIConfig
from lerobot_autotraces.cot.cache import ResultCache
from lerobot_autotraces.cot.configuration_annotate import AnnotateConfig, AnnotateDatasetConfig
from lerobot_autotraces.cot.writer import rationale_row
from lerobot_autotraces.prompting.rationale import load_rationale_table, rationale_of
from lerobot_autotraces.utils.jsonl_log import JsonlLogError
from tests.cot.chat_server import MALFORMED, ChatServer
from tests.fixtures import refusal

BIN = Path(sys.executable).parent
KEY_ENV, KEY = "AUTOTRACES_TEST_KEY", "sk-test-do-not-leak-5f3a9c"


@pytest.fixture
def dataset(sample_dataset_root, tmp_path) -> Path:
    """A private copy of the session's sample dataset (3 episodes x 24 frames, frame index = index)."""
    return Path(shutil.copytree(sample_dataset_root, tmp_path / "dataset"))


def config(root: Path, url: str | None = None, episodes=None, **overrides) -> AnnotateConfig:
    openai = OpenAIConfig(
        base_url=url or "",
        model="test-vlm",
        api_key_env=KEY_ENV,
        timeout_s=0.5,
        backoff_s=0.01,
        max_retries=3,
    )
    return AnnotateConfig(
        dataset=AnnotateDatasetConfig(root=root, repo_id="local/sample", episodes=episodes),
        backend="openai" if url else "geometric",
        progress=False,
        openai=openai,
        **overrides,
    )


def cot_rows(root: Path, style: str = "cot") -> dict[int, list[str]]:
    """Frame index -> every `style` row's content, read straight from the parquet shards."""
    rows: dict[int, list[str]] = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path)
        if "language_events" not in table.column_names:
            continue
        for index, events in zip(
            table.column("index").to_pylist(), table.column("language_events").to_pylist(), strict=True
        ):
            texts = [r["content"] for r in events or [] if r["style"] == style]
            if texts:
                rows[index] = texts
    return rows


@pytest.mark.slow
def test_every_sample_ends_done_or_failed_with_its_reason(dataset, monkeypatch, caplog):
    monkeypatch.setenv(KEY_ENV, KEY)
    # The k-th distinct prompt meets faults[k], one per request; the last two never recover.
    faults = [
        ["500"],
        ["429", "429"],
        ["slow"],
        ["drop"],
        ["badbody"],
        ["prose"],
        ["prose", "prose"],
        ["500"] * 9,
    ]
    with ChatServer(faults=faults, key=KEY, slow_s=1.0) as server:
        report = run(config(dataset, server.url, episodes=[0], concurrency=4))
    assert report["samples"] == 24 and report["done"] == 22 and report["from_cache"] == 0
    reasons = sorted(f["reason"] for f in report["failed"])
    assert reasons[0] == "HTTP 500; gave up after 4 attempts"
    assert reasons[1].startswith("invalid answer after one re-prompt: the reply is not a JSON object")
    assert report["retries"] == 1 + 2 + 1 + 1 + 1 + 3
    assert report["replies"] == 22 + 1 + 2  # one re-prompt that succeeded, one that did not
    assert report["tokens"] == {
        "prompt": server.usage["prompt_tokens"],
        "completion": server.usage["completion_tokens"],
    }
    counts = sorted({len(r["images"]) for r in server.requests})
    assert counts == [3, 4, 5, 6]  # 1-4 camera frames (fewer at the episode start), overlay, sketch

    failed = {f["index"] for f in report["failed"]}
    rows = cot_rows(dataset)
    assert set(rows) == set(range(24)) - failed
    assert all(len(texts) == 1 and texts[0].startswith("Environment: A person") for texts in rows.values())
    assert not cot_rows(dataset).keys() & set(range(24, 72))
    assert json.loads((dataset / "meta/cot_annotations/report.json").read_text()) == report

    stock = LeRobotDataset("local/sample", root=dataset)
    assert stock.meta.has_language_columns
    done = min(set(rows))
    item = stock[done]
    assert rationale_of(item["language_events"], item["language_persistent"], "cot") == rows[done][0]
    assert load_rationale_table(dataset, "cot") == {i: texts[0] for i, texts in rows.items()}

    with ChatServer(key=KEY) as again:
        rerun = run(config(dataset, again.url, episodes=[0], concurrency=4))
    assert (
        len(again.requests) == 2 and rerun["done"] == 24 and rerun["from_cache"] == 22 and not rerun["failed"]
    )
    assert set(cot_rows(dataset)) == set(range(24))
    assert KEY not in caplog.text


@pytest.mark.slow
def test_requests_spread_over_servers_and_a_failing_one_is_retried_elsewhere(dataset, monkeypatch, caplog):
    monkeypatch.setenv(KEY_ENV, KEY)
    always_500 = [["500"] * 50] * 100
    with ChatServer(key=KEY) as good, ChatServer(faults=always_500, key=KEY) as failing:
        report = run(config(dataset, f"{good.url},{failing.url}", episodes=[0], concurrency=4))
    assert report["done"] == 24 and not report["failed"]
    assert len(good.requests) == 24 and len(failing.requests) >= 6  # about half went there first
    assert report["retries"] == len(failing.requests)  # each moved to the other server at once

    # A server that refuses the key is left out; the run goes on with the other one.
    with ChatServer(key=KEY) as good, ChatServer(key="another-key") as refusing:
        report = run(config(dataset, f"{refusing.url},{good.url}", episodes=[1], concurrency=2))
    assert report["done"] == 24 and not report["failed"] and len(refusing.requests) <= 2
    assert f"HTTP 401 from {refusing.url}" in caplog.text and "leaving that server out" in caplog.text
    assert KEY not in caplog.text


@pytest.mark.slow
def test_malformed_replies_are_retried_and_the_run_still_reports(dataset, monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    # Each kind of malformed 200 once (then a valid reply), and two frames that never get one.
    faults = [[fault] for fault in MALFORMED] + [["badusage"] * 9, ["nochoices"] * 9]
    with ChatServer(faults=faults, key=KEY, huge_bytes=2**22) as server:
        cfg = config(dataset, server.url, episodes=[0], concurrency=4)
        cfg.openai.timeout_s, cfg.openai.max_body_bytes = 5.0, 2**20  # no fault here is a timeout
        report = run(cfg)
    assert report["samples"] == 24 and report["done"] == 22 and report["retries"] == len(MALFORMED) + 3 + 3
    assert sorted(f["reason"] for f in report["failed"]) == [
        "the reply is not a chat completion (no choices); gave up after 4 attempts",
        "the reply is not a chat completion (usage.prompt_tokens is not a number); gave up after 4 attempts",
    ]
    assert report["tokens"] == {
        "prompt": server.usage["prompt_tokens"],
        "completion": server.usage["completion_tokens"],
    }
    assert json.loads((dataset / "meta/cot_annotations/report.json").read_text()) == report
    assert set(cot_rows(dataset)) == set(range(24)) - {f["index"] for f in report["failed"]}


@pytest.mark.slow
def test_no_file_or_log_record_holds_the_key_whatever_the_server_echoes(
    dataset, tmp_path, monkeypatch, caplog
):
    """The server echoes the Authorization header and the bare key into answers, error bodies,
    malformed bodies, headers and status lines; the key must end up nowhere."""
    caplog.set_level(logging.DEBUG)
    monkeypatch.setenv(KEY_ENV, KEY)
    faults = [["500"], ["429"], ["400"], ["nochoices", "notjson", "gzip"], ["notjson"] * 9, ["400"]]
    with ChatServer(faults=faults, key=KEY, echo=True) as server:
        cfg = config(dataset, server.url, episodes=[0], concurrency=4)
        cfg.openai.timeout_s = 5.0  # no fault here is a timeout
        report = run(cfg)
    assert all(r["authorization"] == f"Bearer {KEY}" for r in server.requests)
    assert report["done"] == 21 and len(report["failed"]) == 3
    reasons = sorted(f["reason"] for f in report["failed"])
    assert reasons[0].startswith("HTTP 400: EEE") and "EEE*** Bearer" in reasons[0]  # cut after redacting
    assert reasons[2] == "the reply is not JSON; gave up after 4 attempts"
    rows = cot_rows(dataset)
    assert len(rows) == 21 and all("Bearer *** / ***" in texts[0] for texts in rows.values())

    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert dataset / "meta/cot_annotations/cache.jsonl" in files
    assert dataset / "meta/cot_annotations/report.json" in files
    for piece in (KEY, KEY[:10], KEY[-10:]):
        assert not [str(p) for p in files if piece.encode() in p.read_bytes()], piece
        assert piece not in caplog.text
        assert not [r for r in caplog.records if piece in r.getMessage()]


def _records(cache: Path) -> list[dict]:
    """The cache's complete records (a line cut short by the kill is not one)."""
    records = []
    for line in cache.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return records


@pytest.mark.slow
def test_a_killed_run_reruns_with_no_lost_or_duplicated_rationale(dataset, tmp_path, monkeypatch, caplog):
    env = dict(os.environ, HF_HUB_OFFLINE="1", **{KEY_ENV: KEY})
    cache = dataset / "meta" / "cot_annotations" / "cache.jsonl"
    with ChatServer(key=KEY, delay_s=0.08) as server:
        command = [
            str(BIN / "autotraces-annotate"),
            f"--dataset.root={dataset}",
            "--backend=openai",
            f"--openai.base_url={server.url}",
            "--openai.model=test-vlm",
            f"--openai.api_key_env={KEY_ENV}",
            "--concurrency=2",
        ]
        killed = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and killed.poll() is None:
            if cache.exists() and cache.read_text().count("\n") >= 10:
                break
            time.sleep(0.02)
        killed.send_signal(signal.SIGKILL)
        output = killed.communicate()[0].decode()
        assert killed.returncode == -signal.SIGKILL, output[-2000:]
        done_before = [record["index"] for record in _records(cache)]
        asked_before = len(server.requests)
        assert 10 <= len(done_before) < 72 and not cot_rows(dataset)
        assert asked_before - len(done_before) <= 2  # a kill loses only the requests in flight

        monkeypatch.setenv(KEY_ENV, KEY)
        report = run(config(dataset, server.url, concurrency=2))
    rerun_prompts = [r["text"] for r in server.requests[asked_before:]]
    assert len(rerun_prompts) == len(set(rerun_prompts)) == 72 - len(done_before)
    assert report["done"] == 72 and report["from_cache"] == len(done_before) and not report["failed"]
    rows = cot_rows(dataset)
    assert sorted(rows) == list(range(72)) and all(len(texts) == 1 for texts in rows.values())
    assert sorted(r["index"] for r in _records(cache)) == list(range(72))  # each sample cached once

    leaks = [str(p) for p in tmp_path.rglob("*") if p.is_file() and KEY.encode() in p.read_bytes()]
    assert not leaks and KEY not in output and KEY not in caplog.text


def _add_interjection(root: Path, index: int) -> dict:
    """Put a foreign (interjection) row on one frame, as another annotator would."""
    path = next((root / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    events = table.column("language_events").to_pylist()
    row = {
        "role": "user",
        "content": "Stop, please!",
        "style": "interjection",
        "camera": None,
        "tool_calls": None,
    }
    position = table.column("index").to_pylist().index(index)
    events[position] = [*events[position], row]
    import pyarrow as pa

    names = [n for n in table.column_names if n != "language_events"]
    table = pa.Table.from_arrays(
        [table.column(n) for n in names] + [pa.array(events)], [*names, "language_events"]
    )
    pq.write_table(table, path)
    return row


def test_annotating_some_episodes_keeps_every_other_row(dataset):
    first = run(config(dataset))
    assert (
        first["done"] == 72 and first["replies"] == 72 and first["tokens"] == {"prompt": 0, "completion": 0}
    )
    before = cot_rows(dataset)
    assert sorted(before) == list(range(72))
    interjection = _add_interjection(dataset, 30)

    assert run(config(dataset))["from_cache"] == 72  # same prompts: nothing asked again
    again = run(config(dataset, episodes=[0], geometric=GeometricConfig(slow_mps=5.0)))
    assert again["samples"] == 24 and again["from_cache"] == 0
    after = cot_rows(dataset)
    assert {i: after[i] for i in range(24, 72)} == {i: before[i] for i in range(24, 72)}
    assert all("slowly" in after[i][0] for i in range(23)) and sorted(after) == list(range(72))
    stock = LeRobotDataset("local/sample", root=dataset)
    assert interjection in stock[30]["language_events"]
    assert rationale_row(after[30][0], "cot") in stock[30]["language_events"]


def test_a_cache_that_is_a_link_is_never_appended_through(tmp_path):
    elsewhere = tmp_path / "elsewhere.jsonl"  # dangling: read as empty, the first append would create it
    (tmp_path / "cache.jsonl").symlink_to(elsewhere)
    cache = ResultCache(tmp_path / "cache.jsonl")
    with pytest.raises(JsonlLogError, match="is a symbolic link"):
        cache.append({"index": 0, "prompt_hash": "a", "status": "done", "rationale": "r0"})
    assert not elsewhere.exists()


def test_cache_skips_a_line_cut_short_and_appends_after_it(tmp_path):
    path = tmp_path / "cache.jsonl"
    cache = ResultCache(path)
    cache.append({"index": 0, "prompt_hash": "a", "status": "done", "rationale": "r0"})
    cache.append({"index": 1, "prompt_hash": "a", "status": "failed", "reason": "HTTP 500"})
    cache.close()
    with path.open("a") as file:
        file.write('{"index": 2, "prompt_hash": "a", "sta')  # killed mid-write
    cache = ResultCache(path)
    assert cache.get(0, "a")["rationale"] == "r0"
    assert cache.get(0, "b") is None and cache.get(1, "a") is None  # other prompt; failures are retried
    cache.append({"index": 2, "prompt_hash": "a", "status": "done", "rationale": "r2"})
    cache.close()
    reopened = ResultCache(path)
    assert reopened.get(2, "a")["rationale"] == "r2"
    reopened.close()


# Resuming from the cache trusts none of it: a torn last line is redone, anything else wrong is refused.


def _cache_lines(root: Path, edit) -> tuple[Path, list[str]]:
    """Annotate episode 0, then set the cache to `edit(lines)`; the cache and its original lines."""
    assert run(config(root, episodes=[0]))["done"] == 24
    cache = root / "meta" / "cot_annotations" / "cache.jsonl"
    lines = cache.read_text().splitlines(keepends=True)
    cache.write_text("".join(edit(lines)))
    return cache, lines


def _annotate_args(root: Path) -> list[str]:
    return [f"--dataset.root={root}", "--dataset.episodes=[0]", "--progress=false"]


@pytest.mark.parametrize("tear", ["mid-json", "no-newline"])
def test_a_torn_last_cache_line_is_dropped_with_a_warning_and_asked_again(dataset, caplog, tear):
    cut = (lambda line: line[:50]) if tear == "mid-json" else (lambda line: line.rstrip("\n"))
    cache, lines = _cache_lines(dataset, lambda lines: [*lines[:-1], cut(lines[-1])])
    with caplog.at_level(logging.WARNING):
        report = run(config(dataset, episodes=[0]))
    assert "cache.jsonl: line 24 is cut short" in caplog.text and "will be redone" in caplog.text
    assert report["done"] == 24 and report["from_cache"] == 23 and not report["failed"]
    text = cache.read_text()
    assert text.endswith("\n") and sorted(r["index"] for r in map(json.loads, text.splitlines())) == list(
        range(24)
    )  # each sample once, the redone one appended on a clean line
    assert set(cot_rows(dataset)) == set(range(24))


def test_a_broken_cache_line_before_the_last_is_refused_naming_the_file_and_line(dataset, capsys):
    cache, _ = _cache_lines(dataset, lambda lines: [lines[0], lines[1][:30] + "\n", *lines[2:]])
    before = cache.read_text()
    line = refusal(capsys, main, _annotate_args(dataset))
    assert line.startswith(f"autotraces-annotate: {cache} line 2 is not valid JSON: the file is corrupt")
    assert cache.read_text() == before
    cache.write_text(before.replace('"status": "done"', '"status": "maybe"', 1))
    with pytest.raises(JsonlLogError, match="line 1 is no sample record: 'status' is 'maybe'"):
        ResultCache(cache)


def test_a_sample_done_twice_in_the_cache_is_refused_naming_it(dataset, capsys):
    cache, lines = _cache_lines(dataset, lambda lines: [*lines, lines[3]])
    record = json.loads(lines[3])
    line = refusal(capsys, main, _annotate_args(dataset))
    assert line == (
        f"autotraces-annotate: {cache} holds frame {record['index']} done for prompt "
        f"{record['prompt_hash']} twice (lines 4 and 25); delete that line to keep the rest of the cache, "
        "or the file to annotate again."
    )


def test_cache_records_of_other_settings_are_kept_but_never_reused(dataset):
    # The prompt hash holds every setting that shapes an answer (backend, its thresholds, the prompt):
    # records of other settings are not refused, they simply match no sample of this run.
    cache, lines = _cache_lines(dataset, lambda lines: lines)
    other = run(config(dataset, episodes=[0], geometric=GeometricConfig(slow_mps=5.0)))
    assert other["done"] == 24 and other["from_cache"] == 0
    assert len(cache.read_text().splitlines()) == 48 and cache.read_text().startswith("".join(lines))
    assert run(config(dataset, episodes=[0]))["from_cache"] == 24  # the first settings' records still serve
