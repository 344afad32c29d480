#!/usr/bin/env bash
# Fine-tune the shipped model on real KITTI frames + simulator output with object
# pasting (issue 9), resumably: run it again after an interruption and it continues
# from the run's last checkpoint.
#
# Usage: scripts/train-real.sh [RUN_DIR] [EPOCHS]   (defaults runs/real-mix, 8)
#   CYOLO_TRAIN_BIN  a `cyolo` built with --features train (default target/release/cyolo)
#   SYNTH_DIR        simulator output (default data/synth; made with the model's seed if absent)
#   REAL_DIR         real KITTI-layout frames (default ../shared/data/kitti/training)
#   INIT_FROM        checkpoint to start from (default models/complex-yolo-v1.ckpt)
#   PASTE            1 (default) pastes database objects, 0 does not
#   LR               peak learning rate (default 3e-4)
#   REAL_WEIGHT      sampling weight of the real frames against the simulator's 1 (default 1)
#   SEED             seed of the run's sampling, pasting and augmentation (default 7)
#   ACTIVATION       leaky or relu: fine-tune the (Mish) checkpoint with that activation,
#                    for INT8 (default: the flag is not passed, i.e. mish or
#                    CYOLO_TRAIN_ACTIVATION); same as EXTRA="--activation leaky"
#   ROWS, COLS       BEV grid (default 256 x 512; 512 x 1024 is the thesis's 0.078 m grid)
#   EXTRA            more `cyolo train` flags for a new run (e.g. "--epoch-frames 400")
set -euo pipefail
run="${1:-runs/real-mix}"
epochs="${2:-8}"
bin="${CYOLO_TRAIN_BIN:-target/release/cyolo}"
synth="${SYNTH_DIR:-data/synth}"
real="${REAL_DIR:-../shared/data/kitti/training}"
init="${INIT_FROM:-models/complex-yolo-v1.ckpt}"
paste=()
[ "${PASTE:-1}" = 1 ] && paste=(--paste)
act=()
[ -n "${ACTIVATION:-}" ] && act=(--activation "$ACTIVATION")

if [ ! -f "$synth/synth.json" ]; then
  "$bin" synth --out "$synth" --frames 2000 --seed 7
fi
if [ -f "$run/state.json" ]; then
  exec "$bin" train --resume "$run" --epochs "$epochs"
fi
# shellcheck disable=SC2086
exec "$bin" train --run-dir "$run" --epochs "$epochs" \
  --source "$synth,split=train,val=val,weight=1" \
  --source "$real,split=configs/splits/kitti-real-train.txt,val=configs/splits/kitti-real-val.txt,weight=${REAL_WEIGHT:-1},fov=camera" \
  --init-from "$init" "${paste[@]}" \
  --epoch-frames 400 --batch-size 4 --lr "${LR:-3e-4}" --warmup-epochs 0.5 \
  --rows "${ROWS:-256}" --cols "${COLS:-512}" --width 1.0 --seed "${SEED:-7}" --workers 2 --val-max-frames 100 \
  "${act[@]}" ${EXTRA:-}
