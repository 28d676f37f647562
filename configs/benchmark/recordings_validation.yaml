# With four times the recordings, does stage 2 read the history and the goal? Chosen on the VALIDATION split
# only (the test splits are never read here). On the demo world's 8 training drives the plain recipe
# recalls each drive by its frames and ignores history and goal, and the history-and-goal MLP halves its
# validation error from 4 to 35 recordings (BENCHMARKS.md). This world is ceiling_data_scaling's: 56
# recordings (35 train, 8 validation, 13 test). `point` is budget_validation's recipe, 500 steps x batch 4
# (2,000 samples, 1.3 epochs; where budget_validation's curve flattens) with a checkpoint every 125 steps
# for the validation learning curve, beside both ceilings, in open and closed loop. About 55 min on 2 cores (a stage-2 step takes
# 3-4.5 s on a quiet machine, 15-30 s beside another job).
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
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
  - name: privileged_ceiling           # the same MLP also fed the simulator's perception of each frame
    baseline: privileged_ceiling
# Closed loop on VALIDATION seeds (5000 on; no recording's scene seed) of the three trained families: `point`
# and both ceilings drive beside straight-to-goal, each re-planning every step.
closed_loop: {tasks: [corridor, plaza, street], episodes: 16, seed: 5000, episode_time_s: 120, batch_size: 8,
              references: [straight_to_goal]}
claims:
  - {better: point, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point, worse: state_ceiling, metric: L2, source: what history and goal allow}
