# The countdown against the paper's coordinates-only PointEncoder, on the demo's world and budget, at the
# trained horizons (5, 8, 10) and at horizons never trained (12, 15, 20). Run the demo first
# (autotraces-demo --output_dir=outputs/demo): its data and its `autotraces-point` checkpoint are reused;
# the coordinates-only variant trains its own stage 1 (16 steps) and stage 2 (100 steps x batch 2) with
# the demo's recipe.
#   autotraces-benchmark --config_path=configs/benchmark/demo_countdown.yaml
name: demo_countdown
output_dir: outputs/demo_countdown
train_dataset: {name: train, root: outputs/demo/data/scenes/train, repo_id: demo/train}
test_datasets:
  - {name: held_out_split, root: outputs/demo/data/scenes/test, repo_id: demo/test}
  - {name: held_out_scene, root: outputs/demo/data/held_out_scene/test, repo_id: demo/held_out_test}
horizons: [5, 8, 10, 12, 15, 20]
max_samples: 24
batch_size: 24
device: cpu
methods:
  - name: autotraces-point
    checkpoint: outputs/demo/runs/autotraces-point/checkpoints/last/pretrained_model
  - name: coordinates-only-stage1
    evaluate: false
    train_args: [--policy.type=autotraces, --policy.stage=1, --policy.point_time_encoding=false,
                 --policy.backbone=smollm2-scratch, --policy.video_frames=4, --policy.optimizer_lr=0.001, --steps=16,
                 --save_freq=16, --batch_size=2, --num_workers=0, --log_freq=10, --policy.device=cpu,
                 --policy.push_to_hub=false]
  - name: autotraces-point-coordinates-only
    train_args: ["--policy.path={checkpoint:coordinates-only-stage1}", --policy.stage=2, --policy.optimizer_lr=0.001,
                 --policy.optimizer_text_head_lr_scale=10, --policy.optimizer_point_modules_lr_scale=3,
                 --policy.point_loss_weight=0.2, --steps=100, --save_freq=100, --batch_size=2, --num_workers=0,
                 --log_freq=10, --policy.device=cpu, --policy.push_to_hub=false]
claims:
  - {better: autotraces-point, worse: autotraces-point-coordinates-only, metric: IEAcc, source: countdown}
  - {better: autotraces-point, worse: autotraces-point-coordinates-only, metric: L2, source: countdown}
