# Diffusion's schedule and budget, chosen on the VALIDATION split of synthetic_cpu.yaml's world (the same
# spec, seed and fractions, so the same recordings and splits; the test splits are never read here).
# synthetic_cpu trains Diffusion 200 steps x batch 8 with LeRobot's optimizer preset: Adam at 1e-4 under a
# cosine schedule with 500 warmup steps. The schedule is built for `--steps`, so 200 steps never leave the
# warmup: the rate climbs from 0 to 4e-5 and the run ends there. Against that recipe, the same policy
# trains 400 steps x batch 8 (3,200 samples, 40 min on 2 cores at ~6 s a step) with 50 warmup steps, so the
# peak rate is reached and the cosine decays to zero at step 400, a checkpoint every 100 steps for the validation
# learning curve (open loop, L2 at T = 10, 48 samples). Both drive validation seeds (5000 on, no
# recording's scene seed) of the trained families beside straight-to-goal. Both sample with DDIM in 25
# steps at evaluation, as the published synthetic_cpu run did (DDPM's 100 at training); sampled with DDPM-100
# afterwards (BENCHMARKS.md), the 400-step checkpoint is better still, so synthetic_cpu now samples so.
# The 400-step recipe from the world-pretrained ResNet-18 (the one act_budget_validation's ACT started from)
# is compared with the random start, both sampled with DDPM-100 (the chosen sampler); added after the first
# run, whose trainings and evaluations a rerun reuses.
#   HF_HUB_OFFLINE=1 autotraces-benchmark --config_path=configs/benchmark/diffusion_budget_validation.yaml
name: diffusion_budget_validation
output_dir: outputs/diffusion_budget_validation
synthetic: {families: "corridor,plaza,street", episodes: 40, held_out_family: office, held_out_episodes: 12,
            test_fraction: 0.2, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/diffusion_budget_validation/data/scenes/val,
     repo_id: diffusion_budget_validation/val}
horizons: [5, 8, 10]
max_samples: 96
learning_curve_horizon: 10
learning_curve_samples: 48
batch_size: 24
device: cpu
methods:
  - name: diffusion-warmup500-200       # synthetic_cpu's recipe: 200 steps inside LeRobot's 500-step warmup
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 "--policy.crop_shape=[112,144]", --policy.pretrained_backbone_weights=null,
                 --policy.use_group_norm=true, --steps=200, --save_freq=200, --batch_size=8, --num_workers=0,
                 --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
    eval_policy_overrides: {noise_scheduler_type: DDIM, num_inference_steps: 25}
  - name: diffusion-warmup50-400        # the peak rate reached at step 50, cosine to zero at step 400
    learning_curve: true
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 "--policy.crop_shape=[112,144]", --policy.pretrained_backbone_weights=null,
                 --policy.use_group_norm=true, --policy.scheduler_warmup_steps=50, --steps=400, --save_freq=100,
                 --batch_size=8, --num_workers=0, --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
    eval_policy_overrides: {noise_scheduler_type: DDIM, num_inference_steps: 25}
  - name: diffusion-warmup50-400-ddpm100  # the same checkpoint sampled as trained (DDPM, 100 steps)
    checkpoint: outputs/diffusion_budget_validation/runs/diffusion-warmup50-400/checkpoints/last/pretrained_model
  - name: diffusion-warmup50-400-world-resnet  # that recipe from the ResNet-18 pretrained on world renderings
    # (autotraces-init-policy, as act_budget_validation's ACT); a pretrained ResNet keeps its BatchNorm, so
    # LeRobot's --policy.use_group_norm is false here. Sampled with DDPM-100, as synthetic_cpu samples it.
    world_pretrained_backbone: true
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 "--policy.crop_shape=[112,144]", --policy.pretrained_backbone_weights=null,
                 --policy.use_group_norm=false, --policy.scheduler_warmup_steps=50, --steps=400, --save_freq=400,
                 --batch_size=8, --num_workers=0, --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
closed_loop: {tasks: [corridor, plaza, street], episodes: 8, seed: 5000, episode_time_s: 120, batch_size: 8,
              n_action_steps: 5, references: [straight_to_goal], compare_to: diffusion-warmup500-200}
claims:
  - {better: diffusion-warmup50-400, worse: diffusion-warmup500-200, metric: L2, source: the schedule and budget chosen on validation}
  - {better: diffusion-warmup500-200, worse: constant_velocity, metric: L2, source: baseline}
  - {better: diffusion-warmup50-400, worse: constant_velocity, metric: L2, source: baseline}
  - {better: diffusion-warmup50-400-world-resnet, worse: diffusion-warmup50-400-ddpm100, metric: L2,
     source: pretrained perception chosen on validation}
