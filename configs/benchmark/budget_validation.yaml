# How long stage 2 must train before the embedded default stops writing the dataset's mean path, chosen on
# the VALIDATION split only (the test splits are never read here). Recipe: the world-pretrained frozen
# vision tower (`smollm2`, its frame features computed once), 0.5 m noise on the fed answer points, the
# demo's learning rates; the budget is 1000 steps x batch 4 (4,000 samples, 8.6 epochs of the 463-sample
# train split) against the demo's 100 x 2, with a checkpoint every 125 steps for the validation learning
# curve, beside the history-and-goal MLP. 73 min on 2 cores; results in BENCHMARKS.md.
#   autotraces-benchmark --config_path=configs/benchmark/budget_validation.yaml
name: budget_validation
output_dir: outputs/budget_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/budget_validation/data/scenes/val, repo_id: budget_validation/val}
horizons: [5, 8, 10]
max_samples: 48
learning_curve_horizon: 10
learning_curve_samples: 48
batch_size: 24
device: cpu
methods:
  - name: stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --steps=1000, --save_freq=125,
                 --batch_size=4, --num_workers=0, --log_freq=25, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
claims:
  - {better: point, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point, worse: state_ceiling, metric: L2, source: what history and goal allow}
