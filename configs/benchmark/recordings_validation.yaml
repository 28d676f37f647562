# With four times the recordings, does stage 2 read the history and the goal, and does camera dropout make
# it? Chosen on the VALIDATION split only (the test splits are never read here). On the demo world's 8
# training drives the plain recipe recalls each drive by its frames and ignores history and goal, and the
# history-and-goal MLP halves its validation error from 4 to 35 recordings (BENCHMARKS.md). This world is
# ceiling_data_scaling's: 56 recordings (35 train, 8 validation, 13 test). Two arms from the same stage-1
# checkpoint, one change apart: `point` (budget_validation's recipe) and `point_camera_dropout` (half of the
# training samples see every frame as its own mean colour, --policy.camera_dropout=0.5), each 500 steps x
# batch 4 (2,000 samples, where budget_validation's curve flattens) with a checkpoint every 125 steps for
# the validation learning curve, beside both ceilings. About 95 min on 2 cores.
#   autotraces-benchmark --config_path=configs/benchmark/recordings_validation.yaml
name: recordings_validation
output_dir: outputs/recordings_validation
synthetic: {families: "corridor,plaza,street", episodes: 56, held_out_family: office, held_out_episodes: 1,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/recordings_validation/data/scenes/val, repo_id: recordings_validation/val}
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
  - name: point_camera_dropout
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --policy.camera_dropout=0.5,
                 --steps=500, --save_freq=125, --batch_size=4, --num_workers=0, --log_freq=25,
                 --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
  - name: privileged_ceiling           # the same MLP also fed the simulator's perception of each frame
    baseline: privileged_ceiling
claims:
  - {better: point_camera_dropout, worse: point, metric: L2, source: one change on validation}
  - {better: point_camera_dropout, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point_camera_dropout, worse: state_ceiling, metric: L2, source: what history and goal allow}
