# The countdown against the paper's coordinates-only PointEncoder on the synthetic benchmark's data, at
# the trained horizons (5, 8, 10) and at horizons never trained (12, 15, 20), 200 samples per test set.
# Run configs/benchmark/synthetic_cpu.yaml first: its data and its `autotraces-point` checkpoint are
# reused; the coordinates-only variant trains its own stage 1 (40 x 2) and stage 2 (100 x 2) with the
# same recipe (its PointEncoder reads coordinates only, so stage 1's checkpoint cannot be shared).
#   HF_HUB_OFFLINE=1 autotraces-benchmark --config_path=configs/benchmark/synthetic_cpu_countdown.yaml
name: synthetic_cpu_countdown
output_dir: outputs/benchmark/synthetic_cpu_countdown
train_dataset: {name: train, root: outputs/benchmark/synthetic_cpu/data/scenes/train, repo_id: synthetic_cpu/train}
test_datasets:
  - {name: held_out_split, root: outputs/benchmark/synthetic_cpu/data/scenes/test, repo_id: synthetic_cpu/test}
  - {name: held_out_scene, root: outputs/benchmark/synthetic_cpu/data/held_out_scene/test,
     repo_id: synthetic_cpu/held_out_test}
horizons: [5, 8, 10, 12, 15, 20]
max_samples: 200
batch_size: 25
device: cpu
methods:
  - name: autotraces-point
    checkpoint: outputs/benchmark/synthetic_cpu/runs/autotraces-point/checkpoints/last/pretrained_model
  - name: coordinates-only-stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.point_time_encoding=false,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.001, --steps=40,
                 --save_freq=40, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: autotraces-point-coordinates-only
    train_args: ["--policy.path={checkpoint:coordinates-only-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
claims:
  - {better: autotraces-point, worse: autotraces-point-coordinates-only, metric: IEAcc, source: countdown}
  - {better: autotraces-point, worse: autotraces-point-coordinates-only, metric: L2, source: countdown}
