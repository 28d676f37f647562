# The paper's Table 1 setting: every method trained on SCAND's train split (converted with
# autotraces-convert --source=scand), evaluated on its test split, plus the cross-scene Table 2 sets.
name: scand
output_dir: outputs/benchmark/scand
train_dataset: {name: scand_train, root: data/scand/train, repo_id: local/scand_train}
test_datasets:
  - {name: scand, root: data/scand/test, repo_id: local/scand_test}
  - {name: gostanford, root: data/gostanford/test, repo_id: local/gostanford_test}
  - {name: recon, root: data/recon/test, repo_id: local/recon_test}
horizons: [5, 8, 10]
batch_size: 8
device: cuda
methods:
  - name: autotraces-point
    train_args: [--policy.type=autotraces, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf, --policy.dtype=bfloat16,
                 --policy.push_to_hub=false, --batch_size=4, --steps=61300]
  - name: llava-video-text
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=text, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf,
                 --policy.dtype=bfloat16, --policy.push_to_hub=false, --batch_size=4, --steps=61300]
  - name: autotraces-fixed
    train_args: [--policy.type=autotraces, --policy.trajectory_mode=fixed, --policy.backbone=llava-hf/LLaVA-NeXT-Video-7B-hf,
                 --policy.dtype=bfloat16, --policy.push_to_hub=false, --batch_size=4, --steps=61300]
  - name: act
    train_args: [--policy.type=act, --policy.chunk_size=20, --policy.n_action_steps=20, --policy.push_to_hub=false,
                 --batch_size=32, --steps=50000]
  - name: diffusion
    train_args: [--policy.type=diffusion, --policy.horizon=24, --policy.n_action_steps=20, --policy.n_obs_steps=2,
                 --policy.crop_shape=[112,144], --policy.push_to_hub=false, --batch_size=32, --steps=50000]
  - name: constant_velocity
    baseline: constant_velocity
