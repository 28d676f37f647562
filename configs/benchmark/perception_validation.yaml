# What the embedded default sees through, and how stage 2 feeds its answer points, chosen on the demo's
# VALIDATION split only (the test splits are never read here): the world-pretrained frozen vision tower
# (`smollm2`) against the random one trained with the policy (`smollm2-scratch`), and plain teacher forcing
# against Gaussian noise of 0.5 m on the fed answer points (`fed_point_noise_m`). Everything else is the
# demo's recipe and budget (SmolLM2-135M, 4 frames, batch 2, stage 1 16 steps, stage 2 100 steps).
#   autotraces-benchmark --config_path=configs/benchmark/perception_validation.yaml
name: perception_validation
output_dir: outputs/perception_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/perception_validation/data/scenes/val, repo_id: perception_validation/val}
horizons: [5, 8, 10]
max_samples: 24
batch_size: 24
device: cpu
methods:
  - name: stage1-pretrained
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: stage1-scratch
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2-scratch,
                 --policy.video_frames=4, --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2,
                 --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-pretrained-noise
    train_args: ["--policy.path={checkpoint:stage1-pretrained}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --steps=100, --save_freq=100,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-pretrained-plain
    train_args: ["--policy.path={checkpoint:stage1-pretrained}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-scratch-noise
    train_args: ["--policy.path={checkpoint:stage1-scratch}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --policy.fed_point_noise_m=0.5, --steps=100, --save_freq=100,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-scratch-plain
    train_args: ["--policy.path={checkpoint:stage1-scratch}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100,
                 --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: constant_velocity
    baseline: constant_velocity
claims:
  - {better: point-pretrained-noise, worse: point-scratch-noise, metric: L2, source: pretrained tower}
  - {better: point-pretrained-plain, worse: point-scratch-plain, metric: L2, source: pretrained tower}
  - {better: point-pretrained-noise, worse: point-pretrained-plain, metric: L2, source: fed-point noise}
  - {better: point-scratch-noise, worse: point-scratch-plain, metric: L2, source: fed-point noise}
  - {better: point-pretrained-noise, worse: constant_velocity, metric: L2, source: baseline}
