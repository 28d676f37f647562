# ACT's learning rate and budget, chosen on the VALIDATION split of synthetic_cpu.yaml's world (the same
# spec, seed and fractions, so the same recordings and splits; the test splits are never read here).
# synthetic_cpu trains ACT 400 steps x batch 8 at LeRobot's default rate (1e-5, backbone 1e-5) from a random
# ResNet-18 (no hub here for its ImageNet weights), while every AutoTraces rate was chosen on validation:
# a baseline gets the same knob. Both rates train 1,000 steps x batch 8 (8,000 samples), a checkpoint every
# 200 steps for the validation learning curve (open loop, L2 at T = 10, 48 samples), and drive validation
# seeds (5000 on, no recording's scene seed) of the trained families beside straight-to-goal. The default
# rate, still improving at 8,000 samples, then trains 1,000 steps more from its last checkpoint. The same
# recipe also starts from world-pretrained perception: a ResNet-18 trained on the embedded tower's corpus
# and targets (autotraces-init-policy), fine-tuned and frozen, against ACT's random start: both worse
# (BENCHMARKS.md), so synthetic_cpu keeps the random start.
#   autotraces-benchmark --config_path=configs/benchmark/act_budget_validation.yaml
name: act_budget_validation
output_dir: outputs/act_budget_validation
synthetic: {families: "corridor,plaza,street", episodes: 40, held_out_family: office, held_out_episodes: 12,
            test_fraction: 0.2, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/act_budget_validation/data/scenes/val, repo_id: act_budget_validation/val}
horizons: [5, 8, 10]
max_samples: 96
learning_curve_horizon: 10
learning_curve_samples: 48
batch_size: 24
device: cpu
methods:
  - name: act-lr1e-5                   # LeRobot's default rate, as synthetic_cpu trains it
    learning_curve: true
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --steps=1000, --save_freq=200, --batch_size=8, --num_workers=0,
                 --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: act-lr1e-4                   # ten times it, backbone included
    learning_curve: true
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --policy.optimizer_lr=0.0001, --policy.optimizer_lr_backbone=0.0001,
                 --steps=1000, --save_freq=200, --batch_size=8, --num_workers=0, --log_freq=50,
                 --policy.device=cpu, --policy.push_to_hub=false]
  - name: act-lr1e-5-continued         # act-lr1e-5's last checkpoint, 1,000 steps more (a fresh optimizer; ACT's
    learning_curve: true               # rate is constant, so only Adam's moments restart): samples 8,000-16,000
    train_args: ["--policy.path={checkpoint:act-lr1e-5}", --steps=1000, --save_freq=200, --batch_size=8,
                 --num_workers=0, --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: act-lr1e-5-world-resnet       # act-lr1e-5's recipe from the ResNet-18 pretrained on world renderings
    learning_curve: true                # (autotraces-init-policy; the random-start row stays beside it)
    world_pretrained_backbone: true
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --steps=1000, --save_freq=200, --batch_size=8, --num_workers=0,
                 --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: act-lr1e-5-world-resnet-frozen  # the same start, the ResNet-18 kept as pretrained (backbone rate 0),
    learning_curve: true                  # as the AutoTraces policy keeps its tower
    world_pretrained_backbone: true
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --policy.optimizer_lr_backbone=0.0, --steps=1000, --save_freq=200,
                 --batch_size=8, --num_workers=0, --log_freq=50, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
  - name: state_ceiling                # history and goal only, fitted on the train split (README)
    baseline: state_ceiling
closed_loop: {tasks: [corridor, plaza, street], episodes: 8, seed: 5000, episode_time_s: 120, batch_size: 8,
              n_action_steps: 5, references: [straight_to_goal], compare_to: act-lr1e-5}
claims:
  - {better: act-lr1e-4, worse: act-lr1e-5, metric: L2, source: the rate chosen on validation}
  - {better: act-lr1e-5-continued, worse: act-lr1e-5, metric: L2, source: the budget chosen on validation}
  - {better: act-lr1e-5-world-resnet, worse: act-lr1e-5, metric: L2, source: pretrained perception}
  - {better: act-lr1e-5-world-resnet-frozen, worse: act-lr1e-5, metric: L2, source: "pretrained perception, frozen"}
  - {better: act-lr1e-5, worse: constant_velocity, metric: L2, source: baseline}
  - {better: act-lr1e-4, worse: constant_velocity, metric: L2, source: baseline}
