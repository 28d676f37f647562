# Can stage 2 learn the first answer waypoint from the context when it is the whole answer? In every
# variant of `context_validation.yaml` the first waypoint, the only one teacher forcing leaves to the
# history, the goal and the camera, is the dataset's mean step (std 2.7 cm across samples, the truth's
# 25 cm). Here every training answer is one waypoint (`train_horizon_range=[1,1]`), so the whole L1 term is
# that waypoint's, on the demo's VALIDATION split only, beside constant velocity and the state ceiling at
# T = 1. Library default otherwise (world-pretrained frozen tower), the demo's rates and budget (stage 1
# 16 x 2, stage 2 100 x 2). About 15 min on 2 cores.
#   autotraces-benchmark --config_path=configs/benchmark/first_waypoint_validation.yaml
name: first_waypoint_validation
output_dir: outputs/first_waypoint_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/first_waypoint_validation/data/scenes/val, repo_id: first_waypoint_validation/val}
horizons: [1]
max_samples: 48
learning_curve_horizon: 1
learning_curve_samples: 48
batch_size: 24
device: cpu
methods:
  - name: stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 "--policy.train_horizon_range=[1,1]", --policy.optimizer_lr=0.001, --steps=16, --save_freq=16,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-first-waypoint
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The same, with the answer opening on the last two history waypoints fed again
  # (--policy.answer_opening_waypoints=2): the first waypoint is decoded at a fed `<point>`, as the later
  # ones are. Stage 1's weights, this run's own prompt settings (init_checkpoint).
  - name: point-first-waypoint-opening
    learning_curve: true
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:stage1}", --policy.stage=2,
                 --policy.backbone=smollm2, --policy.video_frames=4, "--policy.train_horizon_range=[1,1]",
                 --policy.answer_opening_waypoints=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The same opening, with a LayerNorm on the state the PointHead reads (--policy.point_head_input_norm),
  # from a stage 1 built with that head (the head itself trains in stage 2 only).
  - name: stage1-norm
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 "--policy.train_horizon_range=[1,1]", --policy.point_head_input_norm=true,
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-first-waypoint-opening-norm
    learning_curve: true
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:stage1-norm}", --policy.stage=2,
                 --policy.backbone=smollm2, --policy.video_frames=4, "--policy.train_horizon_range=[1,1]",
                 --policy.answer_opening_waypoints=2, --policy.point_head_input_norm=true,
                 --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
claims:
  - {better: point-first-waypoint, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-first-waypoint, worse: state_ceiling, metric: L2, source: what history and goal allow}
  - {better: point-first-waypoint-opening, worse: point-first-waypoint, metric: L2, source: the opening}
  - {better: point-first-waypoint-opening, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-first-waypoint-opening-norm, worse: point-first-waypoint-opening, metric: L2, source: the head's input norm}
  - {better: point-first-waypoint-opening-norm, worse: constant_velocity, metric: L2, source: baseline}
