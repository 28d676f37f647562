# How the demo's stage-2 recipe was chosen: each candidate trained on the demo's train split at the
# demo's budget (SmolLM2-135M, 4 frames, batch 2, 100 steps of stage 2 after 16 of stage 1; text: 40
# steps) and scored on its VALIDATION split only; the test splits are never read here.
#   autotraces-benchmark --config_path=configs/benchmark/demo_validation.yaml
name: demo_validation
output_dir: outputs/demo_validation
synthetic: {families: "corridor,plaza,street", episodes: 14, held_out_family: office, held_out_episodes: 3,
            test_fraction: 0.25, val_fraction: 0.15, seed: 0, workers: 2}
test_datasets:
  - {name: val, root: outputs/demo_validation/data/scenes/val, repo_id: demo_validation/val}
horizons: [5, 8, 10]
max_samples: 24
batch_size: 24
device: cpu
methods:
  - name: autotraces-stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.backbone=smollm2-scratch, --policy.video_frames=4,
                 --policy.optimizer_lr=0.001, --steps=16, --save_freq=16, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # Per-group boosts (text head and new token rows 10x, point modules 3x, L1 weight 0.2), raw metres.
  - name: point-metres-boost
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-normalized-boost
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.point_coordinates=normalized,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-increments-boost
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.point_coordinates=increments,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # No per-group boosts and the paper's equal loss weights.
  - name: point-metres-plain
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The text baseline with and without the same text-head boost.
  - name: text-boost
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.max_new_tokens=168,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --steps=40, --save_freq=40, --batch_size=2,
                 --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: text-plain
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.max_new_tokens=168,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.001,
                 --steps=40, --save_freq=40, --batch_size=2,
                 --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  # The peak learning rate, for both methods, around the 1e-3 above.
  - name: point-metres-boost-lr3e-4
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.0003,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: point-metres-boost-lr3e-3
    train_args: ["--policy.path={checkpoint:autotraces-stage1}", --policy.stage=2, --policy.optimizer_lr=0.003,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: text-plain-lr3e-4
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.max_new_tokens=168,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.0003,
                 --steps=40, --save_freq=40, --batch_size=2,
                 --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
  - name: text-plain-lr3e-3
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.max_new_tokens=168,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.003,
                 --steps=40, --save_freq=40, --batch_size=2,
                 --num_workers=0, --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
claims:
  - {better: point-normalized-boost, worse: point-metres-boost}
  - {better: point-increments-boost, worse: point-metres-boost}
  - {better: point-metres-boost, worse: point-metres-plain}
  - {better: text-boost, worse: text-plain}
  - {better: point-metres-boost, worse: point-metres-boost-lr3e-4}
  - {better: point-metres-boost, worse: point-metres-boost-lr3e-3}
  - {better: text-plain, worse: text-plain-lr3e-4}
  - {better: text-plain, worse: text-plain-lr3e-3}
