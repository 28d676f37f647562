# The paper's setting (Table 1, Figs. 4-5): every method trained on SCAND's train split (converted with
# autotraces-convert --source=scand), evaluated on its test split, plus the cross-scene Table 2 sets.
# AutoTraces trains as the paper does: stage 1 (chain-of-thought rationales, annotate the train split
# first) chained into stage 2, LLaVA-NeXT-Video-7B in 4 bits (QLoRA) with LoRA r = alpha = 32, 8-bit
# AdamW; "without CoT" is stage 2 alone. Settings are the paper's; choose any change on data/scand/val.
name: scand
output_dir: outputs/benchmark/scand
train_dataset: {name: scand_train, root: data/scand/train, repo_id: local/scand_train}
validation_dataset: {name: scand_val, root: data/scand/val, repo_id: local/scand_val}
test_datasets:
  - {name: scand, root: data/scand/test, repo_id: local/scand_test}
  - {name: gostanford, root: data/gostanford/test, repo_id: local/gostanford_test}
  - {name: recon, root: data/recon/test, repo_id: local/recon_test}
horizons: [5, 8, 10]
batch_size: 8
device: cuda
methods:
  - name: autotraces-stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf,
                 --policy.dtype=bfloat16, --policy.load_in_4bit=true, --policy.push_to_hub=false,
                 --batch_size=4, --steps=12300]
  - name: autotraces-point
    learning_curve: true
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=2e-4,
                 --batch_size=4, --steps=61300, --save_freq=10000]
  - name: autotraces-point-without-cot
    train_args: [--policy.type=autotraces, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf, --policy.dtype=bfloat16,
                 --policy.load_in_4bit=true, --policy.push_to_hub=false, --batch_size=4, --steps=61300]
  - name: llava-video-text
    learning_curve: true
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf,
                 --policy.dtype=bfloat16, --policy.load_in_4bit=true, --policy.push_to_hub=false, --batch_size=4,
                 --steps=61300, --save_freq=10000]
  - name: autotraces-fixed
    # init_checkpoint, not --policy.path: the latter would keep stage 1's `point` prompt step.
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:autotraces-stage1}",
                 --policy.stage=2, --policy.trajectory_mode=fixed, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf,
                 --policy.dtype=bfloat16, --policy.load_in_4bit=true, --policy.push_to_hub=false,
                 --policy.optimizer_lr=2e-4, --batch_size=4, --steps=61300]
  - name: act
    train_args: [--policy.type=act, --policy.chunk_size=20, --policy.n_action_steps=20, --policy.push_to_hub=false,
                 --batch_size=32, --steps=50000]
  - name: diffusion
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 "--policy.crop_shape=[112,144]", --policy.push_to_hub=false, --batch_size=32, --steps=50000]
  - name: constant_velocity
    baseline: constant_velocity
  - name: goal_line
    baseline: goal_line
claims:
  - {better: autotraces-point, worse: llava-video-text, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: llava-video-text, metric: IEAcc, source: paper Table 1}
  - {better: autotraces-point, worse: autotraces-point-without-cot, metric: L2, source: paper Fig. 4}
  - {better: autotraces-point, worse: autotraces-fixed, metric: L2, source: paper Fig. 5}
  - {better: autotraces-point, worse: act, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: diffusion, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: constant_velocity, metric: L2, source: baseline}
