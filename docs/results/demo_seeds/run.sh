#!/bin/bash
# The demo's `point` (stage 1 + stage 2) and ACT trained again with other lerobot-train seeds on the data of a
# finished demo run (default /tmp/demo_run), each evaluated on both test sets as the demo evaluates them:
# how far its numbers move when only the training's random state (or a machine's rounding) changes. It runs
# with the machine's own kernels and threads (the demo's default pins AVX2 kernels on 2 threads: README).
# Usage, from the repository root: bash docs/results/demo_seeds/run.sh [DEMO_DIR] [SEEDS...]
set -euo pipefail
. .venv/bin/activate
export HF_HUB_OFFLINE=1
DEMO=${1:-/tmp/demo_run}; shift || true
SEEDS=${*:-1001 1002 1003}
D=outputs/demo_seeds
DATA=(--dataset.repo_id=demo/train --dataset.root=$DEMO/data/scenes/train)
COMMON=(--batch_size=2 --num_workers=0 --log_freq=10 --policy.device=cpu --policy.push_to_hub=false)
evaluate() {  # name checkpoint
  for set in held_out_split:$DEMO/data/scenes/test held_out_scene:$DEMO/data/held_out_scene/test; do
    [ -f $D/eval/$1/${set%%:*}/metrics.csv ] || autotraces-eval --policy.path=$2 --name=$1 --dataset.root=${set#*:} \
      --max_samples=24 "--horizons=[5,8,10]" --batch_size=32 --sensitivity_samples=8 --output_dir=$D/eval/$1/${set%%:*} \
      > $D/eval_$1_${set%%:*}.log 2>&1
  done
}
mkdir -p $D/runs
for seed in $SEEDS; do
  echo "[$(date +%T)] seed $seed: stage 1"
  S1=$D/runs/stage1-$seed
  [ -f $S1/checkpoints/last/pretrained_model/model.safetensors ] || lerobot-train --seed=$seed --policy.type=autotraces \
    --policy.stage=1 --steps=16 --save_freq=16 --policy.optimizer_lr=0.001 --policy.backbone=smollm2-scratch \
    --policy.video_frames=4 "${COMMON[@]}" "${DATA[@]}" --output_dir=$S1 > $S1.log 2>&1
  echo "[$(date +%T)] seed $seed: stage 2"
  S2=$D/runs/point-$seed
  [ -f $S2/checkpoints/last/pretrained_model/model.safetensors ] || lerobot-train --seed=$seed \
    --policy.path=$S1/checkpoints/last/pretrained_model --policy.stage=2 --policy.optimizer_lr=0.001 \
    --policy.optimizer_text_head_lr_scale=10 --policy.optimizer_point_modules_lr_scale=3 --policy.point_loss_weight=0.2 \
    --steps=100 --save_freq=100 "${COMMON[@]}" "${DATA[@]}" --output_dir=$S2 > $S2.log 2>&1
  evaluate point-$seed $S2/checkpoints/last/pretrained_model
  echo "[$(date +%T)] seed $seed: ACT"
  A=$D/runs/act-$seed
  [ -f $A/checkpoints/last/pretrained_model/model.safetensors ] || lerobot-train --seed=$seed --policy.type=act \
    --policy.pretrained_backbone_weights=null --policy.chunk_size=20 --policy.n_action_steps=20 --steps=100 --save_freq=100 \
    --batch_size=8 --num_workers=0 --log_freq=10 --policy.device=cpu --policy.push_to_hub=false "${DATA[@]}" \
    --output_dir=$A > $A.log 2>&1
  evaluate act-$seed $A/checkpoints/last/pretrained_model
done
echo "[$(date +%T)] done"
