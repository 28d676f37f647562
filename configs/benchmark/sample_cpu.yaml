# The embedded default on CPU: `autotraces-sample-data --output_dir=outputs/sample` (train) and
# `autotraces-sample-data --output_dir=outputs/sample_test --seed=1` (test), then this suite.
name: sample_cpu
output_dir: outputs/benchmark/sample_cpu
train_dataset: {name: sample, root: outputs/sample, repo_id: local/sample}
test_datasets:
  - {name: sample_test, root: outputs/sample_test, repo_id: local/sample_test}
horizons: [5, 8, 10]
batch_size: 8
device: cpu
methods:
  - name: autotraces-point
    train_args: [--policy.type=autotraces, --policy.backbone=smollm2-scratch, --policy.device=cpu, --policy.push_to_hub=false,
                 --batch_size=2, --steps=200, --num_workers=0, --save_freq=200]
  - name: llava-video-text
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.backbone=smollm2-scratch,
                 --policy.device=cpu, --policy.push_to_hub=false, --batch_size=2, --steps=200, --num_workers=0,
                 --save_freq=200]
  - name: act
    train_args: [--policy.type=act, --policy.pretrained_backbone_weights=null, --policy.chunk_size=20,
                 --policy.n_action_steps=20, --policy.device=cpu, --policy.push_to_hub=false, --batch_size=8,
                 --steps=400, --num_workers=0, --save_freq=400]
  - name: constant_velocity
    baseline: constant_velocity
  - name: goal_line
    baseline: goal_line
