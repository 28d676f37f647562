# The paper's comparisons on the synthetic world, on a CPU, in one resumable command:
#   HF_HUB_OFFLINE=1 autotraces-benchmark --config_path=configs/benchmark/synthetic_cpu.yaml
# world (SCAND-style bags) -> autotraces-convert (train / val / test by recording) -> geometric rationales
# -> stage 1 -> every method through stock lerobot-train -> evaluation on the held-out split and the
# held-out `office` family (>= 200 samples each) -> claims with paired intervals, learning curves on val
# -> closed loop on every trained family and the held-out `office`, with a closed-loop learning curve of
# `point` and ACT on validation seeds. Sized for 2 hours on 2 cores before the closed loop covered the trained
# families and drew learning curves (BENCHMARKS.md); those add roughly 25-35 min, and ACT's 1,000 steps about
# 12 min more than the 400 it was measured with, Diffusion's 400 steps about 20 min more than its 200 and
# its DDPM-100 sampling about 4x DDIM-25's time (not yet measured together).
# Every AutoTraces run sees through the random vision tower (`smollm2-scratch`) these numbers were measured
# with; the world-pretrained frozen one (`smollm2`, the library default) is compared with it on validation
# in configs/benchmark/perception_validation.yaml first.
# Budgets (steps x batch) are stated per method. The recipe is the one chosen on validation
# (configs/benchmark/demo_validation.yaml), at the budgets it was chosen at: stage 2 100 x 2, the text
# baseline 40 x 2 at its own peak rate (3e-4) without the text-head boost it was worse with.
# Horizons 5, 8, 10 are trained; 15 and 20 never are. The paper's coordinates-only PointEncoder against
# the countdown: configs/benchmark/synthetic_cpu_countdown.yaml, after this suite.
name: synthetic_cpu
output_dir: outputs/benchmark/synthetic_cpu
synthetic: {families: "corridor,plaza,street", episodes: 40, held_out_family: office, held_out_episodes: 12,
            test_fraction: 0.2, val_fraction: 0.15, seed: 0, workers: 2}
horizons: [5, 8, 10, 15, 20]
max_samples: 200
learning_curve_horizon: 10
learning_curve_samples: 48
batch_size: 25
device: cpu
methods:
  - name: autotraces-stage1            # 40 steps x batch 2
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2-scratch, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --steps=40, --save_freq=40, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: autotraces-point             # stage 1 + 100 steps x batch 2
    learning_curve: true
    # Closed loop: asked for the 5 motions it executes before re-planning (open loop asks each T itself).
    eval_policy_overrides: {inference_horizon: 5}
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=25, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: autotraces-point-without-cot # 100 steps x batch 2, no stage 1 (Fig. 4)
    horizons: [5, 8, 10]               # the trained horizons (Fig. 4)
    train_args: [--policy.type=autotraces, --policy.backbone=smollm2-scratch, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --policy.optimizer_text_head_lr_scale=10,
                 --policy.optimizer_point_modules_lr_scale=3, --policy.point_loss_weight=0.2, --steps=100,
                 --save_freq=100, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: autotraces-fixed             # one pass, fixed length (Fig. 5), stage 1 + 100 x 2
    horizons: [5, 8, 10]               # the trained horizons (Fig. 5)
    # init_checkpoint, not --policy.path: the latter would keep stage 1's `point` prompt step.
    train_args: [--policy.type=autotraces, "--policy.init_checkpoint={checkpoint:autotraces-stage1}",
                 --policy.stage=2, --policy.trajectory_mode=fixed, --policy.backbone=smollm2-scratch,
                 --policy.video_frames=4, --policy.optimizer_lr=0.001, --policy.optimizer_text_head_lr_scale=10,
                 --policy.optimizer_point_modules_lr_scale=3, --policy.point_loss_weight=0.2, --steps=100,
                 --save_freq=100, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: llava-video-text             # 40 steps x batch 2 (a text step costs ~2.5 point steps)
    learning_curve: true
    horizons: [5, 10]                  # ~17 ms per token and trajectory: T = 20 would cost ~40 min alone
    # Closed loop: asked for the 5 motions it executes (~60 tokens a plan instead of ~140 at T = 10).
    eval_policy_overrides: {inference_horizon: 5}
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.max_new_tokens=168,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.0003, --steps=40,
                 --save_freq=20, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: act                          # 1,000 steps x batch 8 at LeRobot's default rate (1e-5): both chosen on
    learning_curve: true               # this world's validation split (act_budget_validation.yaml; the
    # published numbers in BENCHMARKS.md are from 400 x 8, before that choice)
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --steps=1000, --save_freq=200, --batch_size=8, --num_workers=0,
                 --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: diffusion                    # 400 steps x batch 8 with 50 warmup steps (~6 s a step on 2 cores: 40 min),
    # chosen on this world's validation split (diffusion_budget_validation.yaml): LeRobot's 500 warmup steps
    # kept the published 200 x 8 run inside its warmup (BENCHMARKS.md's numbers are from that run).
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 "--policy.crop_shape=[112,144]", --policy.pretrained_backbone_weights=null,
                 --policy.use_group_norm=true, --policy.scheduler_warmup_steps=50, --steps=400, --save_freq=400,
                 --batch_size=8, --num_workers=0, --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
    # Sampled as trained, with DDPM's 100 steps: on val the 400 x 8 checkpoint is better so than with DDIM
    # in 25 steps (-1.04 [-1.31, -0.76] m at T = 10) or in 50, at about 4x DDIM-25's time (BENCHMARKS.md);
    # the published 200 x 8 run was sampled with DDIM-25, chosen on val for that checkpoint.
  - name: constant_velocity
    baseline: constant_velocity
  - name: goal_line
    baseline: goal_line
  - name: state_ceiling                # an MLP on history and goal only, fitted on the train split in seconds
    baseline: state_ceiling            # (best validation point): what the inputs without vision allow
claims:
  - {better: autotraces-point, worse: llava-video-text, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: llava-video-text, metric: IEAcc, source: paper Table 1}
  - {better: autotraces-point, worse: autotraces-point-without-cot, metric: L2, source: paper Fig. 4}
  - {better: autotraces-point, worse: autotraces-fixed, metric: L2, source: paper Fig. 5}
  - {better: autotraces-point, worse: act, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: diffusion, metric: L2, source: paper Table 1}
  - {better: autotraces-point, worse: constant_velocity, metric: L2, source: baseline}
  - {better: autotraces-point, worse: goal_line, metric: L2, source: baseline}
  - {better: autotraces-point, worse: state_ceiling, metric: L2, source: what history and goal allow}
# Closed loop: every family the world trains on (corridor, plaza, street: 8 seeded episodes each) and the
# held-out `office` (16), each its own block of seeds from 1000, the same for every method and reference
# within a family (none is a recording's scene seed: checked before training); every policy executes 5 of
# its motions, then re-plans. Paired differences to autotraces-point, and of every method to each reference,
# per family. Closed-loop learning curve: `point` and ACT drive 2 validation episodes (seeds 5000, 5001) of
# each trained family at every checkpoint they save (point: 25, 50, 75, 100; ACT: 200, ..., 1000), plotted
# beside the open-loop curve in learning_curve.png.
closed_loop: {episodes: 16, trained_episodes: 8, seed: 1000, episode_time_s: 120, batch_size: 8,
              n_action_steps: 5, methods: [autotraces-point, llava-video-text, act, diffusion],
              references: [expert, straight_to_goal, constant_velocity], compare_to: autotraces-point,
              learning_curve_episodes: 2, learning_curve_seed: 5000,
              learning_curve_methods: [autotraces-point, act]}
