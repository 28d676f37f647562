# Whether withholding the camera from half of the stage-2 samples (`camera_dropout=0.5`) makes the answer
# depend on the history and the goal, on the demo's VALIDATION split only (the test splits are never read
# here). At 4,000 samples without it (`budget_validation.yaml`) the policy recalls training drives by their
# frames and ignores the history and the goal (they move its answer 4 and 1 cm), which the history-and-goal
# MLP shows carry most of what is predictable. Recipe of budget_validation (world-pretrained frozen tower,
# 0.5 m noise on the fed answer points, the demo's learning rates), stage 2 400 steps x batch 4 = 1,600
# samples (3.5 epochs), a checkpoint every 100 steps for the validation learning curve. About 60 min on 2 cores.
#   autotraces-benchmark --config_path=configs/benchmark/camera_dropout_validation.yaml
name: camera_dropout_validation
output_dir: outputs/camera_dropout_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/camera_dropout_validation/data/scenes/val, repo_id: camera_dropout_validation/val}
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
  - name: point-camera-dropout
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --policy.camera_dropout=0.5,
                 --steps=400, --save_freq=100, --batch_size=4, --num_workers=0, --log_freq=25,
                 --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
claims:
  - {better: point-camera-dropout, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-camera-dropout, worse: state_ceiling, metric: L2, source: what history and goal allow}
