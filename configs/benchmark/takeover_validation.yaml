# Does the VLM drive further when it also trains on the expert's way back from the states a driver leads
# into? Chosen on the VALIDATION split and validation seeds only (the test splits are never read here).
# The train split is recovery_ceilings' 56-scene world (34 train recordings, the world of
# recordings_validation) combined with two rounds of `autotraces-takeover --takeover_every_s=2
# --takeover_max_s=60 --max_duration_s=12` driven by the privileged ceiling (benchmarks/dagger_ceilings.py
# --labels=takeover --takeover_max_s=60 --rounds=2: 305 + 616 recordings), 956 episodes and 12,919 frames:
#   autotraces-combine --datasets=outputs/recovery_ceilings/data/plain/train,\
#     outputs/dagger_ceilings_60/privileged_takeover_lead_10s_every_2s/takeover_1/data/train,\
#     outputs/dagger_ceilings_60/privileged_takeover_lead_10s_every_2s/takeover_2/data/train \
#     --output_dir=outputs/takeover_data/train --repo_id=takeover_validation/train
#   autotraces-annotate --dataset.root=outputs/takeover_data/train --dataset.repo_id=takeover_validation/train
# `point` is recordings_validation's recipe and budget (500 steps x batch 4 = 2,000 samples), so its
# closed loop reads against recordings_validation's `point` (the same world without takeovers, 0 of 48).
#   autotraces-benchmark --config_path=configs/benchmark/takeover_validation.yaml
name: takeover_validation
output_dir: outputs/takeover_validation
train_dataset: {name: train, root: outputs/takeover_data/train, repo_id: takeover_validation/train}
validation_dataset: {name: val, root: outputs/recovery_ceilings/data/plain/val, repo_id: recovery_ceilings/val}
test_datasets:
  - {name: val, root: outputs/recovery_ceilings/data/plain/val, repo_id: recovery_ceilings/val}
horizons: [5, 8, 10]
max_samples: 96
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
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --steps=500, --save_freq=125,
                 --batch_size=4, --num_workers=0, --log_freq=25, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
closed_loop: {tasks: [corridor, plaza, street], episodes: 16, seed: 5000, episode_time_s: 120, batch_size: 8,
              references: [straight_to_goal]}
claims:
  - {better: point, worse: constant_velocity, metric: L2, source: baseline}
