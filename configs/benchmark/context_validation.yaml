# How the question gives the robot's history and goal, chosen on the demo's VALIDATION split only (the test
# splits are never read here): as `<point>` tokens the PointEncoder embeds (the paper's prompt) against
# coordinates written as text, which the pretrained language model already reads (the answer stays
# `<point>` tokens in both). At the demo's budget the `<point>` context is ignored (its answer moves 2 cm
# when the history is withheld) while the text baseline, which reads the same numbers as text, follows it.
# Then, from the same stage 1, the answer decoded as offsets from constant velocity
# (`point_coordinates=velocity_residual`): the history reaches the answer through the decoder itself.
# Then the PointHead's input norm, with and without the answer opening on the history; then the paper's
# layout, the norm, the norm with the opening, the norm regressing steps (`increments`), the norm with noise
# on the fed answer points and the norm with its own predictions fed back, at six times the samples
# (300 x 4 = 1,200).
# Everything else is the library default (world-pretrained frozen tower, plain teacher forcing) with the
# demo's learning rates and budget (stage 1 16 x 2, stage 2 100 x 2). About 4.5 hours on 2 cores (each
# 1,200-sample run 22-38 min of training and 8 min of evaluation).
#   autotraces-benchmark --config_path=configs/benchmark/context_validation.yaml
name: context_validation
output_dir: outputs/context_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/context_validation/data/scenes/val, repo_id: context_validation/val}
horizons: [5, 8, 10]
max_samples: 48
learning_curve_horizon: 10
learning_curve_samples: 48
batch_size: 24
device: cpu
methods:
  - name: stage1-point-context
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: stage1-text-context
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.context_waypoints=text, --policy.optimizer_lr=0.001, --steps=16, --save_freq=16,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-context-point
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-context}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-context-text
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-text-context}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-velocity-residual
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-context}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.point_coordinates=velocity_residual,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The answer opening on the last two history waypoints fed again (answer_opening_waypoints=2) and a
  # LayerNorm on the state the PointHead reads (point_head_input_norm), which `first_waypoint_validation`
  # found to make the first waypoint follow the history; then the norm alone. Their stage 1 is built
  # with that head (it trains in stage 2 only).
  - name: stage1-point-norm
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.point_head_input_norm=true, --policy.optimizer_lr=0.001, --steps=16, --save_freq=16,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-opening-norm
    learning_curve: true
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:stage1-point-norm}",
                 --policy.stage=2, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.answer_opening_waypoints=2, --policy.point_head_input_norm=true,
                 --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The same at six times the samples: 300 steps x batch 4 = 1,200 samples, with its validation curve.
  - name: point-opening-norm-1200
    learning_curve: true
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:stage1-point-norm}",
                 --policy.stage=2, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.answer_opening_waypoints=2, --policy.point_head_input_norm=true,
                 --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The paper's layout with the same recipe and budget, for a like-for-like comparison at 1,200 samples.
  - name: point-context-point-1200
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-context}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-norm
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-norm}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=50,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-norm-1200
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-norm}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The head norm with each waypoint regressed as its step from the previous one (`increments`): under
  # teacher forcing the step is linearly readable from the state while the absolute waypoint is not
  # (benchmarks/probe_answer_positions.py).
  - name: point-norm-increments-1200
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-norm}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.point_coordinates=increments,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The head norm with 0.5 m Gaussian noise on the fed answer points (`fed_point_noise_m`): with the true
  # previous waypoint fed, "previous + the mean step" is already close, so the answer need not read the
  # context (benchmarks/probe_answer_positions.py).
  - name: point-norm-noise-1200
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-norm}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.fed_point_noise_m=0.5,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The head norm with half the fed answer points the model's own predictions of them (parallel
  # scheduled sampling, `fed_own_prediction_rate`): training sees the prefixes inference writes itself.
  - name: point-norm-own-1200
    learning_curve: true
    train_args: ["--policy.path={checkpoint:stage1-point-norm}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.fed_own_prediction_rate=0.5,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=300, --save_freq=75,
                 --batch_size=4, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
claims:
  - {better: point-velocity-residual, worse: point-context-point, metric: L2, source: velocity residuals}
  - {better: point-velocity-residual, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-context-text, worse: point-context-point, metric: L2, source: context as text}
  - {better: point-context-text, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-context-text, worse: state_ceiling, metric: L2, source: what history and goal allow}
  - {better: point-opening-norm, worse: point-context-point, metric: L2, source: opening and head norm}
  - {better: point-opening-norm, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-opening-norm, worse: state_ceiling, metric: L2, source: what history and goal allow}
  - {better: point-norm, worse: point-context-point, metric: L2, source: head norm}
  - {better: point-opening-norm, worse: point-norm, metric: L2, source: the opening}
  - {better: point-opening-norm-1200, worse: point-opening-norm, metric: L2, source: six times the samples}
  - {better: point-opening-norm-1200, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-opening-norm-1200, worse: point-context-point-1200, metric: L2, source: opening and head norm at 1200 samples}
  - {better: point-context-point-1200, worse: point-context-point, metric: L2, source: six times the samples}
  - {better: point-opening-norm-1200, worse: point-norm-1200, metric: L2, source: the opening at 1200 samples}
  - {better: point-norm-1200, worse: point-context-point-1200, metric: L2, source: head norm at 1200 samples}
  - {better: point-norm-increments-1200, worse: point-norm-1200, metric: L2, source: increments}
  - {better: point-norm-increments-1200, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-norm-noise-1200, worse: point-norm-1200, metric: L2, source: noise on the fed points}
  - {better: point-norm-noise-1200, worse: constant_velocity, metric: L2, source: baseline}
  - {better: point-norm-own-1200, worse: point-norm-1200, metric: L2, source: own predictions fed back}
  - {better: point-norm-own-1200, worse: constant_velocity, metric: L2, source: baseline}
