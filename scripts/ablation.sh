#!/usr/bin/env bash
# Ingredient ablation for the real-scan model (issue 9): short fine-tunes of one budget
# from one checkpoint, each leaving one ingredient out (real frames, object pasting, the
# street simulator), each scored on the real val frames inside the camera's view with
# the final epoch's weights (no epoch picked on val). Resumable: run it again after an
# interruption and finished rows are kept, a row in progress continues from its last
# checkpoint.
#
# Usage: scripts/ablation.sh OUT_DIR
#   CYOLO_TRAIN_BIN  a `cyolo` built with --features train (default target/release/cyolo)
#   START            checkpoint directory every row starts from (required): the
#                    simulation-only release, `git archive 2c279f7 models/complex-yolo-v1.ckpt`
#   OPEN_SYNTH       output of the simulator before the street scenes (commit a97e3c7^),
#                    `cyolo synth --out DIR --frames 2000 --seed 7` built there
#   STREET_SYNTH     output of the street simulator (same command on this commit)
#   EPOCHS           epochs a row (default 3), 400 frames each
#   ROWS             which rows, in order (default "start full no-street no-paste no-real"):
#                    start = no fine-tune; full = street sim + real + pasting; each
#                    no-X = full without one ingredient (no-street: the open-field simulator)
set -euo pipefail
out="${1:?usage: scripts/ablation.sh OUT_DIR}"
bin="${CYOLO_TRAIN_BIN:-target/release/cyolo}"
start="${START:?START: the checkpoint every row starts from}"
open="${OPEN_SYNTH:?OPEN_SYNTH: the open-field simulator output}"
street="${STREET_SYNTH:?STREET_SYNTH: the street simulator output}"
epochs="${EPOCHS:-3}"
rows="${ROWS:-start full no-street no-paste no-real}"
real=../shared/data/kitti/training
real_src="$real,split=configs/splits/kitti-real-train.txt,val=configs/splits/kitti-real-val.txt,weight=1,fov=camera"
mkdir -p "$out"

# Row name -> training flags (beyond the shared schedule).
flags_for() {
  case "$1" in
    full) echo "--source $street,split=train,val=val,weight=1 --source $real_src --paste" ;;
    no-street) echo "--source $open,split=train,val=val,weight=1 --source $real_src --paste" ;;
    no-paste) echo "--source $street,split=train,val=val,weight=1 --source $real_src" ;;
    no-real) echo "--source $street,split=train,val=val,weight=1 --paste" ;;
    *) echo "unknown row $1" >&2; return 1 ;;
  esac
}

evaluate() { # ROW MODEL.onnx
  "$bin" eval --data "$real" --split configs/splits/kitti-real-val.txt --fov camera \
    --model "$2" --out "$out/$1/eval-real" > /dev/null
  "$bin" eval --data "$street" --split val --model "$2" --out "$out/$1/eval-street" > /dev/null
  rm -rf "$out/$1"/eval-*/pred
}

for row in $rows; do
  dir="$out/$row"
  [ -f "$dir/eval-real/eval.json" ] && { echo "== $row: done"; continue; }
  mkdir -p "$dir"
  if [ "$row" = start ]; then
    "$bin" export --checkpoint "$start" --out "$dir/final.onnx"
  else
    if [ -f "$dir/run/state.json" ]; then
      "$bin" train --resume "$dir/run" --epochs "$epochs"
    else
      # shellcheck disable=SC2046
      "$bin" train --run-dir "$dir/run" --epochs "$epochs" $(flags_for "$row") \
        --init-from "$start" --epoch-frames 400 --batch-size 4 --lr 3e-4 \
        --warmup-epochs 0.5 --rows 256 --cols 512 --width 1.0 --seed 7 --workers 2 \
        --val-max-frames 100
    fi
    "$bin" export --checkpoint "$dir/run/checkpoints/$(printf 'epoch-%03d' "$epochs")" \
      --out "$dir/final.onnx"
  fi
  echo "== $row: evaluate"
  evaluate "$row" "$dir/final.onnx"
done

# One table: real val (camera view) Car recall-sampled BEV AP@0.5, FP/frame at the
# default score; street-sim val Car BEV AP@0.5 Moderate R40.
python3 - "$out" $rows <<'PY'
import json, sys, os
out, rows = sys.argv[1], sys.argv[2:]
def load(row, which):
    return json.load(open(os.path.join(out, row, which, "eval.json")))
def sampled(r, cls):
    return next(e for e in r["sampled"] if e["class"] == cls and e["difficulty"] == "moderate")["ap_r40"]
def fp(r, cls):
    return next(e for e in r["fp_per_frame"] if e["class"] == cls)["fp_per_frame"]
def bev50(r, cls):
    return next(e for e in r["entries"] if e["metric"] == "bev" and e["class"] == cls
                and e["difficulty"] == "moderate" and e["iou_set"] == "iou50")["ap_r40"]
print("| row | real Car AP@0.5 (recall-sampled) | real Ped AP | real FP/frame (Car / Ped / all) | street-sim Car BEV AP@0.5 | street-sim FP/frame |")
print("|---|---|---|---|---|---|")
for row in rows:
    if not os.path.exists(os.path.join(out, row, "eval-street", "eval.json")):
        continue
    r, s = load(row, "eval-real"), load(row, "eval-street")
    print(f"| {row} | {sampled(r, 'Car'):.1f} | {sampled(r, 'Pedestrian'):.1f} | "
          f"{fp(r, 'Car'):.2f} / {fp(r, 'Pedestrian'):.2f} / {fp(r, 'all'):.2f} | "
          f"{bev50(s, 'Car'):.2f} | {fp(s, 'all'):.2f} |")
PY
