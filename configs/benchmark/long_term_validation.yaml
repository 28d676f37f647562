# The countdown PointEncoder against the paper's coordinates-only one when answers run up to T = 20, decided
# on the VALIDATION split only (the test splits are never read here): both trained on answers of T = 5-20
# (`train_horizon_range`), evaluated at trained horizons (5, 10) and at the long-term ones of the paper's
# table (12, 15, 18, 20) by L2 and IEAcc. The recipe is takeover_validation's (world-pretrained frozen
# tower, 0.5 m noise on the fed answer points, per-group boosts), the budget 250 steps x batch 4 = 1,000
# samples of stage 2 per variant, each after its own stage 1 (16 x 2). A world of 24 recordings of the
# trained families, 30 % of them the validation split.
#   HF_HUB_OFFLINE=1 autotraces-benchmark --config_path=configs/benchmark/long_term_validation.yaml
name: long_term_validation
output_dir: outputs/long_term_validation
synthetic: {families: "corridor,plaza,street", episodes: 24, held_out_family: office, held_out_episodes: 1,
            test_fraction: 0.15, val_fraction: 0.3, seed: 0, workers: 2}
validation_dataset: {name: val, root: outputs/long_term_validation/data/scenes/val, repo_id: long_term_validation/val}
test_datasets:
  - {name: val, root: outputs/long_term_validation/data/scenes/val, repo_id: long_term_validation/val}
horizons: [5, 10, 12, 15, 18, 20]
max_samples: 96
sensitivity_samples: 8
learning_curve_horizon: 20
learning_curve_samples: 24
batch_size: 24
device: cpu
methods:
  - name: stage1-countdown
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 "--policy.train_horizon_range=[5,20]", --policy.optimizer_lr=0.001, --steps=16, --save_freq=16,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: stage1-coordinates-only
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.point_time_encoding=false,
                 --policy.backbone=smollm2, --policy.video_frames=4, "--policy.train_horizon_range=[5,20]",
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-countdown
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-countdown}", --policy.stage=2, "--policy.train_horizon_range=[5,20]",
                 --policy.optimizer_lr=0.001, --policy.optimizer_text_head_lr_scale=10,
                 --policy.optimizer_point_modules_lr_scale=3, --policy.point_loss_weight=0.2,
                 --policy.fed_point_noise_m=0.5, --steps=250, --save_freq=125, --batch_size=4, --num_workers=0,
                 --log_freq=25, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-coordinates-only
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-coordinates-only}", --policy.stage=2,
                 "--policy.train_horizon_range=[5,20]", --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --steps=250, --save_freq=125,
                 --batch_size=4, --num_workers=0, --log_freq=25, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
claims:
  - {better: point-countdown, worse: point-coordinates-only, metric: IEAcc, source: countdown}
  - {better: point-countdown, worse: point-coordinates-only, metric: L2, source: countdown}
  - {better: point-countdown, worse: constant_velocity, metric: L2, source: baseline}
