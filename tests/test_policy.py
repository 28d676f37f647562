import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.processor import PolicyProcessorPipeline

from lerobot_autotraces.geometry import compose_actions
from lerobot_autotraces.model.tokenization import TRAJECTORY_TOKENS
from lerobot_autotraces.modeling_autotraces import AutoTracesPolicy
from tests.fixtures import build, inference_batch, overfit, raw_batch, tiny_config


@pytest.fixture(scope="module")
def point_setup(sample_dataset_root):
    return build(sample_dataset_root)


def test_trajectory_tokens_are_in_tokenizer_and_embeddings(point_setup):
    policy, *_ = point_setup
    ids = [policy.model.tokenizer.convert_tokens_to_ids(t) for t in TRAJECTORY_TOKENS]
    assert len(set(ids)) == 3 and policy.model.tokenizer.unk_token_id not in ids
    rows = policy.model.backbone.model.get_input_embeddings().weight.shape[0]
    assert max(ids) < rows == len(policy.model.tokenizer)


def test_only_lora_heads_and_new_rows_train(point_setup):
    policy, *_ = point_setup
    trainable = [n for n, p in policy.named_parameters() if p.requires_grad]
    assert any("lora_A" in n for n in trainable)
    assert any(n.startswith("model.point_encoder") for n in trainable)
    assert any(n.startswith("model.point_head") for n in trainable)
    assert not any("lora" in n and "vision_tower" in n for n in trainable), (
        "LoRA must stay off the vision tower"
    )
    frozen_embed = [n for n, p in policy.named_parameters() if "embed_tokens" in n and not p.requires_grad]
    assert frozen_embed, "the original embedding rows stay frozen"


def test_optimizer_groups_cover_each_trainable_parameter_once(sample_dataset_root):
    policy, *_ = build(
        sample_dataset_root,
        optimizer_lr=1e-3,
        optimizer_text_head_lr_scale=10,
        optimizer_point_modules_lr_scale=3,
    )
    groups = policy.get_optim_params()
    grouped = [id(p) for g in groups for p in g["params"]]
    trainable = [id(p) for p in policy.parameters() if p.requires_grad]
    assert sorted(grouped) == sorted(trainable)
    names = {id(p): n for n, p in policy.named_parameters()}
    rate = {names[id(p)]: g["lr"] for g in groups for p in g["params"]}
    assert rate["model.point_head.mlp.2.weight"] == pytest.approx(3e-3)
    assert all(v == pytest.approx(1e-2) for n, v in rate.items() if "lm_head" in n or "trainable_tokens" in n)
    assert all(v == pytest.approx(1e-3) for n, v in rate.items() if "lora_A" in n)


@pytest.mark.slow
def test_forward_returns_loss_components_as_floats(point_setup):
    policy, pre, _, dataset = point_setup
    policy.train()
    batch = pre(raw_batch(dataset, [3, 10, 20, 30]))
    loss, info = policy.forward(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert isinstance(info["text_loss"], float) and isinstance(info["point_loss"], float)
    assert info["point_loss"] > 0 and info["text_loss"] > 0
    loss.backward()
    grads = {n: p.grad for n, p in policy.named_parameters() if p.requires_grad}
    assert grads["model.point_head.mlp.2.weight"] is not None
    assert all(p.grad is None for p in policy.parameters() if not p.requires_grad)
    policy.zero_grad()


def test_point_targets_are_the_composed_action_chunk(point_setup):
    policy, pre, _, dataset = point_setup
    raw = raw_batch(dataset, [5, 22])
    batch = pre(raw)
    targets = batch["autotraces.trajectory.point_targets"][batch["autotraces.trajectory.target_mask"]]
    horizons = batch["autotraces.trajectory.horizon"].tolist()
    expected = torch.cat([compose_actions(raw["action"][i : i + 1])[0, : horizons[i], :2] for i in range(2)])
    assert torch.allclose(targets, expected, atol=1e-6)
    low, high = policy.config.train_horizon_range
    assert all(low <= h <= high for h in horizons) or horizons[1] <= 1  # index 22 is near its episode end


def test_fed_points_carry_step_and_countdown(point_setup):
    policy, pre, _, dataset = point_setup
    batch = pre(raw_batch(dataset, [5]))
    fed = batch["autotraces.trajectory.point_input_mask"][0]
    times = batch["autotraces.trajectory.point_times"][0][fed]
    known = batch["autotraces.trajectory.point_times_known"][0][fed]
    history, horizon = policy.config.history_length, int(batch["autotraces.trajectory.horizon"][0])
    assert len(times) == history + 1 + horizon
    # History t-L..t-1 has a step and no countdown; the goal has neither.
    assert times[:history, 0].tolist() == list(range(-history, 0))
    assert known[:history].tolist() == [[True, False]] * history and not known[history].any()
    # Answer point k of T: step k, T - k still to come, so the last one reads 0.
    answer = times[history + 1 :]
    assert answer[:, 0].tolist() == list(range(1, horizon + 1))
    assert answer[:, 1].tolist() == list(range(horizon - 1, -1, -1)) and known[history + 1 :].all()
    with pytest.raises(ValueError, match="timing"):
        policy.model.point_encoder(torch.zeros(1, 2))


def test_padded_actions_never_become_targets(point_setup):
    _, pre, _, dataset = point_setup
    last_of_episode = dataset.meta.episodes["dataset_to_index"][0] - 2
    raw = raw_batch(dataset, [last_of_episode])
    valid = int((~raw["action_is_pad"][0]).sum())
    batch = pre(raw)
    assert int(batch["autotraces.trajectory.horizon"][0]) <= valid
    assert int(batch["autotraces.trajectory.target_mask"].sum()) == int(
        batch["autotraces.trajectory.horizon"][0]
    )


@pytest.mark.slow
def test_generation_equals_teacher_forcing(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root)
    indices = [2, 9, 15, 30]
    overfit(policy, pre, dataset, indices)
    horizons = [2, 5, 3, 4]
    batch = pre(inference_batch(dataset, indices, horizons))
    prediction = policy.predict_trajectory(batch)
    assert prediction.num_tokens.tolist() and prediction.executed.dtype == torch.bool
    generated = _last_tokens(policy, batch)
    checked_points = 0
    for i in range(len(indices)):
        # Rebuild sample i alone, without padding, and feed prompt + generated tokens in one pass.
        mask = batch["autotraces.question.attention_mask"][i].bool()
        tokens, points = generated[i]
        ids = torch.cat([batch["autotraces.question.input_ids"][i][mask], torch.tensor(tokens)])[None]
        values = torch.cat([batch["autotraces.question.point_values"][i][mask], torch.zeros(len(tokens), 2)])
        fed = torch.cat(
            [
                batch["autotraces.question.point_input_mask"][i][mask],
                torch.zeros(len(tokens), dtype=torch.bool),
            ]
        )
        times = torch.cat([batch["autotraces.question.point_times"][i][mask], torch.zeros(len(tokens), 2)])
        known = torch.cat(
            [
                batch["autotraces.question.point_times_known"][i][mask],
                torch.zeros(len(tokens), 2, dtype=torch.bool),
            ]
        )
        gen_point_positions = [
            mask.sum().item() + k for k, t in enumerate(tokens) if t == policy.model.token_ids.point
        ]
        for k, (position, value) in enumerate(zip(gen_point_positions, points, strict=True), start=1):
            values[position] = value
            fed[position] = True
            # The k-th generated point of a T-point answer: step k, T - k still to come.
            times[position] = torch.tensor([k, horizons[i] - k], dtype=torch.float)
            known[position] = True
        inputs = {
            "input_ids": ids,
            "attention_mask": torch.ones_like(ids),
            "point_values": values[None],
            "point_input_mask": fed[None],
            "point_times": times[None],
            "point_times_known": known[None],
            "pixel_values_videos": policy._pixel_values(batch["observation.images.front"][i : i + 1]),
        }
        with torch.no_grad():
            hidden = policy.model.hidden_states(inputs)[0]
            logits = policy.model.backbone.logits(hidden)
        prompt_length = int(mask.sum())
        # Every generated token is the argmax of the teacher-forced logits one position earlier.
        predicted = logits[prompt_length - 1 : prompt_length - 1 + len(tokens)].argmax(-1)
        assert predicted.tolist() == tokens
        for position, value in zip(gen_point_positions, points, strict=True):
            decoded = policy.model.point_head(hidden[position - 1])
            assert (decoded - value).abs().max() <= 1e-5
            checked_points += 1
    assert checked_points >= 4, "the overfitted model should emit points"


def _last_tokens(policy, batch):
    """Re-run the generation loop to get raw tokens and points (the policy keeps only the result)."""
    inputs = policy._model_inputs(batch, "autotraces.question.")
    result = policy.model.decode_tokens(inputs, policy.model.max_new_tokens)
    return list(zip(result.tokens, result.points, strict=True))


@pytest.mark.slow
def test_overfitted_policy_executes_requested_horizons(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, train_horizon_range=(3, 3))
    indices = [2, 9, 15, 30]
    overfit(policy, pre, dataset, indices, steps=150)
    batch = pre(inference_batch(dataset, indices, [3] * 4))
    prediction = policy.predict_trajectory(batch)
    assert prediction.executed.all(), prediction
    assert prediction.num_tokens.tolist() == [3 + 3] * 4


def test_predict_action_chunk_and_select_action(point_setup):
    policy, pre, _, dataset = point_setup
    policy.eval()
    batch = pre(inference_batch(dataset, [4, 12], [4, 4]))
    chunk = policy.predict_action_chunk(batch)
    assert chunk.shape == (2, 4, 3)
    waypoints = policy.last_prediction.waypoints
    assert torch.allclose(compose_actions(chunk)[..., :2], waypoints, atol=1e-4)
    policy.reset()
    first = policy.select_action(batch)
    assert first.shape == (2, 3)
    assert torch.allclose(first, chunk[:, 0])
    assert len(policy._action_queue) == 0, "n_action_steps = 1: it re-plans at every step"
    policy.reset()
    assert len(policy._action_queue) == 0


def test_checkpoint_round_trip(point_setup, tmp_path):
    policy, pre, _, dataset = point_setup
    policy.eval()
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    reloaded = AutoTracesPolicy.from_pretrained(tmp_path)
    reloaded_pre = PolicyProcessorPipeline.from_pretrained(
        tmp_path, config_filename="policy_preprocessor.json"
    )
    raw = inference_batch(dataset, [4, 12], [3, 6])
    first, second = pre(dict(raw)), reloaded_pre(dict(raw))
    for key in first:
        if isinstance(first[key], torch.Tensor) and key.startswith("autotraces."):
            assert torch.equal(first[key], second[key]), key
    assert first["autotraces.prompt_settings"] == second["autotraces.prompt_settings"]
    a, b = policy.predict_trajectory(first), reloaded.predict_trajectory(second)
    assert torch.allclose(a.waypoints, b.waypoints, atol=1e-6)


def test_validate_features_names_missing_key():
    cfg = tiny_config()
    cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (18,))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
    with pytest.raises(ValueError, match="observation.images.front"):
        cfg.validate_features()
    cfg.input_features["observation.images.front"] = PolicyFeature(FeatureType.VISUAL, (3, 120, 160))
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    with pytest.raises(ValueError, match="action"):
        cfg.validate_features()


def test_history_length_follows_state_shape():
    cfg = tiny_config()
    cfg.input_features = {
        "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, 120, 160)),
        "observation.state": PolicyFeature(FeatureType.STATE, (10,)),
    }
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
    cfg.validate_features()
    assert cfg.history_length == 4


@pytest.mark.parametrize("mode", ["text", "fixed"])
def test_ablation_modes_train_and_predict(sample_dataset_root, mode):
    policy, pre, _, dataset = build(sample_dataset_root, trajectory_mode=mode, max_new_tokens=12)
    policy.train()
    loss, info = policy.forward(pre(raw_batch(dataset, [3, 10])))
    assert torch.isfinite(loss)
    if mode == "fixed":
        assert info["text_loss"] == 0.0 and info["point_loss"] > 0
    else:
        assert info["point_loss"] == 0.0 and info["text_loss"] > 0
    loss.backward()
    policy.eval()
    longest = policy.config.max_horizon
    prediction = policy.predict_trajectory(pre(inference_batch(dataset, [3, 10], [2, longest])))
    assert prediction.waypoints.shape == (2, longest, 2)
    if mode == "text":
        assert prediction.texts is not None and len(prediction.texts) == 2
        assert not prediction.executed.any()  # an untrained model writes no well-formed list
    else:
        # `fixed` always answers max_horizon points: exactly T only when T is max_horizon.
        assert prediction.executed.tolist() == [False, True]
        assert prediction.num_tokens.tolist() == [0, 0]  # one pass generates no token: TPR 0


RATIONALE = (
    "A person walks ahead on the left; the corridor is free on the right. Keep straight, then turn right."
)


@pytest.mark.parametrize(
    ("stage", "mode"), [(1, "point"), (1, "text"), (2, "point"), (2, "text"), (2, "fixed")]
)
@pytest.mark.slow
def test_every_trainable_parameter_gets_a_gradient(sample_dataset_root, stage, mode):
    """What a stage never uses is frozen, so data-parallel training has no unused parameter to find."""
    policy, pre, _, dataset = build(sample_dataset_root, stage=stage, trajectory_mode=mode)
    policy.train()
    raw = raw_batch(dataset, [3, 10])
    if stage == 1:
        raw["language_events"] = [[_cot_row(RATIONALE)], [_cot_row(RATIONALE)]]
        raw["language_persistent"] = [[], []]
    loss, _ = policy.forward(pre(raw))
    loss.backward()
    missing = [name for name, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert not missing, missing[:5]
    assert any(p.requires_grad for p in policy.model.backbone.vision_parameters)  # the tiny tower trains


def _cot_row(text):
    return {"role": "assistant", "content": text, "style": "cot", "camera": None, "tool_calls": None}


@pytest.mark.slow
def test_stage1_learns_the_rationale_only(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, stage=1)
    raw = raw_batch(dataset, [3, 10])
    raw["language_events"] = [[_cot_row(RATIONALE)], [_cot_row(RATIONALE)]]
    raw["language_persistent"] = [[], []]
    batch = pre(raw)
    labels = batch["autotraces.rationale.labels"][0]
    learned = policy.model.tokenizer.decode(labels[labels != -100], skip_special_tokens=True)
    assert learned.strip() == RATIONALE
    policy.train()
    loss, info = policy.forward(batch)
    assert info["point_loss"] == 0.0 and info["text_loss"] > 0
    loss.backward()
    policy.eval()
    texts = policy.generate_rationale(pre(inference_batch(dataset, [3], [4])))
    assert len(texts) == 1 and isinstance(texts[0], str)


def test_stage1_sample_without_rationale(sample_dataset_root):
    policy, pre, _, dataset = build(sample_dataset_root, stage=1)
    raw = raw_batch(dataset, [3, 10])
    raw["language_events"] = [[_cot_row(RATIONALE)], []]
    raw["language_persistent"] = [[], []]
    batch = pre(raw)
    with pytest.raises(ValueError, match=r"frames \[10\]"):
        policy.forward(batch)
    policy.config.skip_missing_rationale = True
    loss, _ = policy.forward(batch)
    assert torch.isfinite(loss)


def test_rationales_are_looked_up_by_frame_index(tmp_path, monkeypatch):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lerobot_autotraces.processor_autotraces import RATIONALE_KEY, AutoTracesRationaleStep
    from lerobot_autotraces.prompting.rationale import load_rationale_table

    (tmp_path / "data" / "chunk-000").mkdir(parents=True)
    rows = [[_cot_row("first")], [], [{**_cot_row("other"), "style": "vqa"}, _cot_row("third")]]
    pq.write_table(
        pa.table({"index": [0, 1, 2], "language_events": rows}), tmp_path / "data/chunk-000/file-000.parquet"
    )
    assert load_rationale_table(tmp_path, "cot") == {0: "first", 2: "third"}
    step = AutoTracesRationaleStep(dataset_root=str(tmp_path))
    from lerobot.processor import TransitionKey
    from lerobot.processor.converters import create_transition

    out = step(create_transition(complementary_data={"index": torch.tensor([2, 1, 0]), "task": ["a"] * 3}))
    assert out[TransitionKey.COMPLEMENTARY_DATA][RATIONALE_KEY] == ["third", None, "first"]


def test_rationales_from_another_dataset_are_refused_by_name(sample_dataset_root, tmp_path):
    """A stage-1 checkpoint's preprocessor reloaded for a run on another dataset would read the old one's
    rationales: the policy names both datasets and the fix instead of training on them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lerobot_autotraces.processor_autotraces import AutoTracesRationaleStep

    old = tmp_path / "old"
    (old / "data" / "chunk-000").mkdir(parents=True)
    rows = pa.table({"index": list(range(80)), "language_events": [[_cot_row("old rationale")]] * 80})
    pq.write_table(rows, old / "data/chunk-000/file-000.parquet")
    policy, pre, _, dataset = build(sample_dataset_root, stage=1)
    step = next(s for s in pre.steps if isinstance(s, AutoTracesRationaleStep))
    step.dataset_root, step._table = str(old.resolve()), None  # as a reloaded checkpoint's would be
    with pytest.raises(
        ValueError, match=r"read from .*old, but the policy trains on .*--policy.init_checkpoint"
    ):
        policy.forward(pre(raw_batch(dataset, [5, 6])))
