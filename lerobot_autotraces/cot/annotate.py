"""`autotraces-annotate`: a chain-of-thought rationale for every frame of a dataset, in its language columns.

    autotraces-annotate --dataset.root=data/scand/train --backend=geometric
    autotraces-annotate --dataset.root=data/scand/train --backend=openai --concurrency=16 \\
        --openai.base_url=http://localhost:8000/v1 --openai.model=Qwen/Qwen2.5-VL-7B-Instruct \\
        --openai.api_key_env=OPENAI_API_KEY
    autotraces-annotate --dataset.root=data/scand/train --backend=transformers \\
        --transformers.model=Qwen/Qwen2.5-VL-3B-Instruct

Each sample is one request (concurrent up to --concurrency); the HTTP backend retries 429s, 5xxs,
timeouts (of the whole request), dropped connections and replies that are not a chat completion
with exponential back-off, then records the sample as failed with the reason; a reply that is not
a valid answer is re-prompted once, then the sample is recorded as failed with the reason.
Finished samples go to an append-only cache (default <root>/meta/cot_annotations/cache.jsonl), so
a rerun after a crash or a kill redoes only what was in flight and what failed (a cache with a broken
line before its last, or a sample done twice, is refused in one line, exit status 2). At the end the
rationales are written into the dataset (style `cot` rows of `language_events`) and a report (done,
failed with reasons, tokens, seconds) goes to report.json next to the cache. The exit status is 1
when a sample failed.
"""

import json
import logging
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import asdict
from functools import partial
from pathlib import Path
from pprint import pformat
from typing import Any

from tqdm import tqdm

from ..camera import resolve_camera
from ..cli import command, refuse
from ..dataset_contract import NavigationMetadataError, read_navigation_metadata
from ..utils.jsonl_log import JsonlLogError, write_atomic
from .backends import (
    Backend,
    BackendUnusable,
    GeometricBackend,
    OpenAICompatibleBackend,
    Prompt,
    SampleFailure,
    TransformersBackend,
)
from .cache import ResultCache
from .configuration_annotate import AnnotateConfig
from .instruction import AnswerError, parse_answer, reprompt
from .prompting import RequestBuilder
from .samples import FrameReader, read_samples
from .writer import write_rationales

logger = logging.getLogger(__name__)


def make_backend(cfg: AnnotateConfig) -> Backend:
    if cfg.backend == "openai":
        return OpenAICompatibleBackend(cfg.openai, max(1, cfg.concurrency))
    if cfg.backend == "transformers":
        return TransformersBackend(cfg.transformers)
    if cfg.backend == "geometric":
        return GeometricBackend(cfg.geometric, cfg.meta_actions.segment_m)
    raise ValueError(f"--backend must be geometric, openai or transformers, got {cfg.backend!r}")


def annotate_sample(backend: Backend, prompt: Prompt) -> dict[str, Any]:
    """Ask, re-prompt once on an invalid answer; the outcome as a cache record (without its key)."""
    labels = list(prompt.facts.labels)
    start, follow_up = time.monotonic(), []
    tokens = {"prompt_tokens": 0, "completion_tokens": 0, "replies": 0}
    outcome: dict[str, Any]
    for attempt in range(2):
        try:
            reply = backend.complete(prompt, follow_up)
        except SampleFailure as error:
            outcome = {"status": "failed", "reason": str(error)}
            break
        tokens["prompt_tokens"] += reply.prompt_tokens
        tokens["completion_tokens"] += reply.completion_tokens
        tokens["replies"] += 1
        try:
            answer = parse_answer(reply.text, labels)
        except AnswerError as error:
            if attempt == 1:
                outcome = {"status": "failed", "reason": f"invalid answer after one re-prompt: {error}"}
                break
            follow_up = [("assistant", reply.text), ("user", reprompt(str(error), labels))]
            continue
        outcome = {"status": "done", "rationale": answer.rationale, "answer": asdict(answer)}
        break
    return {**outcome, **tokens, "seconds": round(time.monotonic() - start, 3)}


def _frame_reader(cfg: AnnotateConfig) -> FrameReader:
    return FrameReader(
        Path(cfg.dataset.root),
        cfg.dataset.repo_id,
        cfg.prompt.image_key,
        cfg.prompt.offsets,
        cfg.dataset.video_backend,
    )


def _image_size(root: Path, image_key: str) -> tuple[int, int]:
    shape = json.loads((root / "meta" / "info.json").read_text())["features"][image_key]["shape"]
    return int(shape[1]), int(shape[0])


class _Recorder:
    """Records each finished sample the moment its request returns (from the worker thread), so a
    kill loses only requests still in flight."""

    def __init__(self, cache: ResultCache, identity: str, keys: dict[int, str], progress: tqdm) -> None:
        self.cache, self.identity, self.keys, self.progress = cache, identity, keys, progress
        self.failed: dict[int, str] = {}
        self.totals = {"prompt_tokens": 0, "completion_tokens": 0, "replies": 0}
        self._lock = threading.Lock()

    def skipped(self) -> None:
        with self._lock:
            self.progress.update()

    def __call__(self, index: int, future: Future) -> None:
        if future.cancelled() or future.exception() is not None:
            return  # re-raised in the main thread
        record = {
            "index": index,
            "prompt_hash": self.keys[index],
            "backend": self.identity,
            **future.result(),
        }
        with self._lock:
            self.cache.append(record)
            for name in self.totals:
                self.totals[name] += record[name]
            if record["status"] == "failed":
                self.failed[index] = record["reason"]
                logger.warning("Frame %d failed: %s", index, record["reason"])
            self.progress.update()
            self.progress.set_postfix(failed=len(self.failed), refresh=False)


def run(cfg: AnnotateConfig) -> dict[str, Any]:
    """Annotate, write, report; returns the report. Raises BackendUnusable when no request can succeed."""
    started = time.monotonic()
    root = Path(cfg.dataset.root)
    samples = read_samples(root, cfg.prompt.horizon_s, cfg.dataset.episodes)
    cache_dir = cfg.resolved_cache_dir
    cache = ResultCache(cache_dir / "cache.jsonl")  # refused here, before any model loads, if it is broken
    backend = make_backend(cfg)
    frames = _frame_reader(cfg) if backend.needs_images else None
    camera = None
    if frames is not None:
        camera = resolve_camera(
            cfg.camera, read_navigation_metadata(root), *_image_size(root, cfg.prompt.image_key)
        )
        logger.info(
            "Camera overlay: %s", camera or "none (no intrinsics and height known): top-down sketch only"
        )
    builder = RequestBuilder(cfg.prompt, cfg.meta_actions, camera, frames, backend.identity, cfg.style)
    keys: dict[int, str] = {}
    progress = tqdm(
        total=len(samples), unit="sample", desc=f"{cfg.backend} rationales", disable=not cfg.progress
    )
    recorder = _Recorder(cache, backend.identity, keys, progress)
    from_cache = 0
    workers = max(1, min(cfg.concurrency, backend.max_concurrency))
    pending: set[Future] = set()
    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        for sample in samples:
            facts = builder.facts(sample)
            text = builder.text(sample, facts)
            keys[sample.index] = builder.prompt_hash(sample, text)
            if cache.get(sample.index, keys[sample.index]) is not None:
                from_cache += 1
                recorder.skipped()
                continue
            prompt = builder.prompt(sample, facts, text)  # frames are decoded here, in this thread
            while len(pending) >= 2 * workers:
                for future in wait(pending, return_when=FIRST_COMPLETED).done:
                    pending.remove(future)
                    future.result()  # raises BackendUnusable (and bugs) here
            future = pool.submit(annotate_sample, backend, prompt)
            future.add_done_callback(partial(recorder, sample.index))
            pending.add(future)
        for future in wait(pending).done:
            future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # also waits for the recorder callbacks
        progress.close()
        cache.close()
        backend.close()

    rationales = {
        index: record["rationale"]
        for index, key in keys.items()
        if (record := cache.get(index, key)) is not None
    }
    written = write_rationales(root, rationales, keys, cfg.style) if cfg.write else []
    totals = recorder.totals
    report = {
        "dataset": str(root),
        "style": cfg.style,
        "backend": backend.identity,
        "samples": len(samples),
        "done": len(rationales),
        "from_cache": from_cache,
        "failed": [{"index": index, "reason": reason} for index, reason in sorted(recorder.failed.items())],
        "tokens": {"prompt": totals["prompt_tokens"], "completion": totals["completion_tokens"]},
        "replies": totals["replies"],
        "retries": backend.retries,
        "seconds": round(time.monotonic() - started, 2),
        "written_shards": [str(p.relative_to(root)) for p in written],
        "cache": str(cache.path),
    }
    write_atomic(cache_dir / "report.json", json.dumps(report, indent=2, ensure_ascii=False))
    return report


@command("autotraces-annotate", bad_input=(JsonlLogError, NavigationMetadataError))
def main(cfg: AnnotateConfig) -> None:
    logger.info(pformat(asdict(cfg)))
    try:
        report = run(cfg)
    except BackendUnusable as error:
        refuse(
            "autotraces-annotate",
            f"{error}. Finished samples are kept in the cache; fix the backend and rerun.",
        )
    logger.info(
        "%d/%d frames have a rationale (%d from the cache), %d failed, %d+%d tokens, %.1f s; report: %s",
        report["done"],
        report["samples"],
        report["from_cache"],
        len(report["failed"]),
        report["tokens"]["prompt"],
        report["tokens"]["completion"],
        report["seconds"],
        cfg.resolved_cache_dir / "report.json",
    )
    if report["failed"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
