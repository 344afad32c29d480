#!/usr/bin/env bash
# Ship a training run's best epoch as models/complex-yolo-v1.onnx, keep its Burn
# checkpoint beside it (the parity test compares the two), save the run's state so a
# later session can `cyolo train --resume` it, and measure it.
#
# Usage: scripts/ship-model.sh RUN_DIR [EPOCH]
#   CYOLO_TRAIN_BIN  a `cyolo` built with --features train (default target/release/cyolo)
#   CYOLO_BIN        any `cyolo` for eval/render (default: the same)
#   SYNTH_DIR        the run's synthetic data (default data/synth)
#   CKPT             ship this checkpoint directory instead of RUN's EPOCH (e.g. a
#                    `cyolo average` of several epochs); RUN still gives the state to resume
set -euo pipefail
run="${1:?usage: scripts/ship-model.sh RUN_DIR [EPOCH]}"
train_bin="${CYOLO_TRAIN_BIN:-target/release/cyolo}"
bin="${CYOLO_BIN:-$train_bin}"
synth="${SYNTH_DIR:-data/synth}"
epoch="${2:-$(python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(s['best_epoch'] or s['epochs_done'])" "$run/state.json")}"
ckpt="${CKPT:-$run/checkpoints/$(printf 'epoch-%03d' "$epoch")}"
[ -d "$ckpt" ] || { echo "no checkpoint $ckpt" >&2; exit 1; }

echo "== export $ckpt"
"$train_bin" export --checkpoint "$ckpt" --out models/complex-yolo-v1.onnx \
  --git-revision "$(git rev-parse HEAD)"
rm -rf models/complex-yolo-v1.ckpt && mkdir -p models/complex-yolo-v1.ckpt
cp "$ckpt"/{model.bpk,config.json,provenance.json} models/complex-yolo-v1.ckpt/

echo "== resumable run state -> models/complex-yolo-v1.run"
last="$run/checkpoints/$(printf 'epoch-%03d' "$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['epochs_done'])" "$run/state.json")")"
rm -rf models/complex-yolo-v1.run && mkdir -p models/complex-yolo-v1.run/checkpoints
cp "$run"/{train_config.json,state.json,log.csv,loss.png} models/complex-yolo-v1.run/
cp -r "$last" models/complex-yolo-v1.run/checkpoints/

echo "== evaluate"
"$bin" eval --data "$synth" --split val --model models/complex-yolo-v1.onnx --out docs/eval/synth-val
"$bin" eval --data ../shared/data/kitti/training --split configs/splits/kitti-real-val.txt \
  --fov camera --model models/complex-yolo-v1.onnx --out docs/eval/kitti-real-val

echo "== record the measured AP in the model's provenance (same weights, metadata only)"
mapfile -t ap_flags < <(python3 - docs/eval/synth-val/eval.json <<'PY'
import json, sys
report = json.load(open(sys.argv[1]))
for e in report["entries"]:
    if e["metric"] == "bev" and e["difficulty"] == "moderate" and e["iou_set"] in ("iou50", "official"):
        name = "bev_ap50" if e["iou_set"] == "iou50" else "bev_ap_official"
        print("--ap"); print(f"{name}_moderate_r40/{e['class']}={e['ap_r40'] / 100:.4f}")
PY
)
"$train_bin" export --checkpoint "$ckpt" --out models/complex-yolo-v1.onnx \
  --git-revision "$(git rev-parse HEAD)" \
  --data "$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['data'])" "$ckpt/provenance.json") · AP: cyolo eval --data $synth --split val --region model" \
  "${ap_flags[@]}"
rm -rf docs/eval/*/pred

echo "== render"
first_val="$(head -n1 "$synth/ImageSets/val.txt")"
"$bin" render "$synth/velodyne/$first_val.bin" --model models/complex-yolo-v1.onnx \
  --labels "$synth/label_2/$first_val.txt" --calib "$synth/calib/$first_val.txt" \
  --out "docs/img/synth-val-$first_val.png"
"$bin" render ../shared/data/kitti/training/velodyne/000003.bin --model models/complex-yolo-v1.onnx \
  --labels ../shared/data/kitti/training/label_2/000003.txt \
  --calib ../shared/data/kitti/training/calib/000003.txt \
  --image ../shared/data/kitti/training/image_2/000003.png --out docs/img/kitti-000003.png
echo "shipped $ckpt (run state: $run)"
