#!/usr/bin/env bash
# Re-create the shipped toy foundation (adapters/toy/foundation) from scratch: expert demos of the four sim
# tasks with fixed seeds (never the pipeline's demo seeds 0…, never the test worlds 100000…), then stage 0
# (`fp2 pretrain`). Prints the new weights' sha256 for FOUNDATION_SHA256 in adapters/toy/foundation.py.
# About 1 h on 2 CPU cores (demos ~35 min, training ~20 min). Work files go to $FP2_FOUNDATION_WORK.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
WORK="${FP2_FOUNDATION_WORK:-runs/toy_foundation}"
STEPS="${FP2_FOUNDATION_STEPS:-4000}"

demos() {  # task episodes first_seed
  [ -f "$WORK/demos/$1/meta/info.json" ] || .venv/bin/fp2 demos --task "$1" --episodes "$2" --seed "$3" --out "$WORK/demos/$1"
}
demos insert_peg 100 200000
demos insert_ev_charger 60 210000
demos flip_box 40 220000
demos wipe_curve 40 230000

.venv/bin/fp2 pretrain --backend toy --out "$WORK/pretrain" --steps "$STEPS" --batch-size 32 --lr 1e-3 --seed 0 \
  $(for t in insert_peg insert_ev_charger flip_box wipe_curve; do echo --dataset "$WORK/demos/$t"; done) \
  --set image_size=64 --set d_model=64 --set num_layers=2 --set num_heads=4 --overwrite
rm -rf adapters/toy/foundation.new
cp -r "$WORK/pretrain" adapters/toy/foundation.new
rm -f adapters/toy/foundation.new/.fp2-output.json adapters/toy/foundation.new/resume*
rm -rf adapters/toy/foundation && mv adapters/toy/foundation.new adapters/toy/foundation
echo "FOUNDATION_SHA256 = \"$(sha256sum adapters/toy/foundation/model.safetensors | cut -d' ' -f1)\""
