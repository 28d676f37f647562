# The paper's long-term protocol on the synthetic benchmark: `point` and the text baseline are fine-tuned on
# answers of T = 20 (the paper: one epoch of its length-20 samples) and evaluated at T = 12, 15, 18 and 20:
# IEAcc, TPR, L2@S and L1@S with 95 % recording-bootstrap intervals, as the paper's long-term table.
# Run configs/benchmark/synthetic_cpu.yaml first: its data and its `autotraces-point` and `llava-video-text`
# checkpoints are the starting weights (`init_checkpoint`: a fresh run whose prompts ask for T = 20).
#   HF_HUB_OFFLINE=1 autotraces-benchmark --config_path=configs/benchmark/synthetic_cpu_long_term.yaml
# Budgets (steps x batch), sized for about an hour on 2 cores, not yet run: `point` 200 x 2 = 400 samples
# (a T = 20 step is ~25 tokens longer than a T = 10 one), the text baseline 60 x 2 = 120 samples (~290
# answer tokens a sample at T = 20, ~3 times the cost of a `point` step). The text baseline's generation is
# ~17 ms per token and trajectory on 2 cores, so 48 samples per test set, one batch per horizon.
name: synthetic_cpu_long_term
output_dir: outputs/benchmark/synthetic_cpu_long_term
train_dataset: {name: train, root: outputs/benchmark/synthetic_cpu/data/scenes/train, repo_id: synthetic_cpu/train}
test_datasets:
  - {name: held_out_split, root: outputs/benchmark/synthetic_cpu/data/scenes/test, repo_id: synthetic_cpu/test}
  - {name: held_out_scene, root: outputs/benchmark/synthetic_cpu/data/held_out_scene/test,
     repo_id: synthetic_cpu/held_out_test}
horizons: [12, 15, 18, 20]
max_samples: 48
sensitivity_samples: 8
batch_size: 48
device: cpu
methods:
  - name: autotraces-point-long        # synthetic_cpu's point + 200 steps x batch 2 on T = 20 answers
    train_args: [--policy.type=autotraces,
                 --policy.init_checkpoint=outputs/benchmark/synthetic_cpu/runs/autotraces-point/checkpoints/last/pretrained_model,
                 --policy.stage=2, "--policy.train_horizon_range=[20,20]", --policy.backbone=smollm2-scratch,
                 --policy.video_frames=4, --policy.optimizer_lr=0.001, --policy.optimizer_text_head_lr_scale=10,
                 --policy.optimizer_point_modules_lr_scale=3, --policy.point_loss_weight=0.2, --steps=200,
                 --save_freq=200, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: llava-video-text-long        # synthetic_cpu's text baseline + 60 steps x batch 2 on T = 20 answers
    train_args: [--policy.type=autotraces,
                 --policy.init_checkpoint=outputs/benchmark/synthetic_cpu/runs/llava-video-text/checkpoints/last/pretrained_model,
                 --policy.trajectory_mode=text, "--policy.train_horizon_range=[20,20]", --policy.max_new_tokens=320,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.0003,
                 --steps=60, --save_freq=60, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
claims:
  - {better: autotraces-point-long, worse: llava-video-text-long, metric: IEAcc, source: paper long-term table}
  - {better: autotraces-point-long, worse: llava-video-text-long, metric: L2, source: paper long-term table}
  - {better: autotraces-point-long, worse: constant_velocity, metric: L2, source: baseline}
