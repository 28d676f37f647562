#!/bin/bash
# DAgger with the VLM as driver: one round on the long_term_validation world.
set -euo pipefail
. .venv/bin/activate  # from the repository root
export HF_HUB_OFFLINE=1
CK=outputs/long_term_validation/runs/point-countdown/checkpoints/last/pretrained_model
D=outputs/dagger_vlm
ORIG=outputs/long_term_validation/data/scenes/train
VAL=outputs/long_term_validation/data/scenes/val
echo "[$(date +%T)] takeover"
[ -f $D/raw/world_manifest.json ] || autotraces-takeover --driver=$CK --output_dir=$D/raw --format=scand --episodes=24 \
  --families=corridor,plaza,street --seed=20000 --workers=2 --takeover_every_s=2 --takeover_max_s=60 --max_duration_s=12 --overwrite=true
echo "[$(date +%T)] convert"
[ -f $D/data/conversion_report.json ] || autotraces-convert --source=scand --raw_dir=$D/raw --output_dir=$D/data --test_fraction=0 \
  --val_fraction=0 --repo_id=dagger_vlm/takeover --workers=2 --overwrite=true
echo "[$(date +%T)] combine"
[ -f $D/train/meta/navigation.json ] || autotraces-combine --datasets=$ORIG,$D/data/train --output_dir=$D/train --repo_id=dagger_vlm/train
echo "[$(date +%T)] annotate"
autotraces-annotate --dataset.root=$D/train --dataset.repo_id=dagger_vlm/train
ARGS=(--policy.path=$CK --policy.stage=2 "--policy.train_horizon_range=[5,20]" --policy.optimizer_lr=0.001
  --policy.optimizer_text_head_lr_scale=10 --policy.optimizer_point_modules_lr_scale=3 --policy.point_loss_weight=0.2
  --policy.fed_point_noise_m=0.5 --steps=125 --save_freq=125 --batch_size=4 --num_workers=0 --log_freq=25
  --policy.device=cpu --policy.push_to_hub=false)
for arm in dagger continued; do
  if [ $arm = dagger ]; then root=$D/train; repo=dagger_vlm/train; else root=$ORIG; repo=long_term_validation/train; fi
  echo "[$(date +%T)] train $arm"
  [ -f $D/runs/$arm/checkpoints/last/pretrained_model/model.safetensors ] || lerobot-train "${ARGS[@]}" \
    --dataset.repo_id=$repo --dataset.root=$root --output_dir=$D/runs/$arm > $D/train_$arm.log 2>&1
done
echo "[$(date +%T)] closed loop"
CL=(--closed_loop.tasks=corridor,plaza,street --closed_loop.episodes=16 --closed_loop.seed=5000 --closed_loop.n_action_steps=5)
[ -f $D/cl/straight_to_goal/summary.json ] || autotraces-eval --baseline=straight_to_goal "${CL[@]}" --output_dir=$D/cl/straight_to_goal
for arm in start dagger continued; do
  if [ $arm = start ]; then ck=$CK; ref=$D/cl/straight_to_goal; else ck=$D/runs/$arm/checkpoints/last/pretrained_model; ref=$D/cl/start; fi
  echo "[$(date +%T)] closed loop $arm"
  [ -f $D/cl/$arm/summary.json ] || autotraces-eval --policy.path=$ck --name=point-$arm "${CL[@]}" --closed_loop.batch_size=16 \
    --output_dir=$D/cl/$arm --compare_to=$ref
done
echo "[$(date +%T)] open loop"
for arm in dagger continued; do
  ck=$D/runs/$arm/checkpoints/last/pretrained_model
  [ -f $D/ol/$arm/metrics.json ] || autotraces-eval --policy.path=$ck --name=point-$arm --dataset.root=$VAL --dataset.repo_id=long_term_validation/val \
    --horizons=[5,10,20] --max_samples=96 --batch_size=24 --sensitivity_samples=8 --output_dir=$D/ol/$arm
done
echo "[$(date +%T)] done"
