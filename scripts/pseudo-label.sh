#!/usr/bin/env bash
# Pseudo-label unlabelled real scans with a teacher model (self-training, issue 9): writes a
# KITTI-layout folder whose label_2 holds the teacher's confident boxes as objects and its
# unsure ones as 3D DontCare boxes (no target, no penalty in training), so the student sees
# more real backgrounds without learning the teacher's doubts as background.
#
# Usage: scripts/pseudo-label.sh OUT_DIR
#   SCANS    unlabelled KITTI-layout folder with velodyne/ and calib/ (default ../shared/data/kitti/testing)
#   MODEL    teacher ONNX model (default models/complex-yolo-v1.onnx)
#   KEEP     score from which a box becomes a label (default 0.5, the model's default score)
#   IGNORE   score from which a box below KEEP becomes DontCare (default 0.25)
#   CLASSES  space-separated classes kept as labels (default "Car"); the teacher's boxes of
#            other classes become DontCare whatever their score (on real scans its
#            pedestrians are mostly wrong, and a wrong label teaches a false positive)
#   CYOLO    the cyolo binary (default target/release/cyolo)
# The frames are linked, not copied; ImageSets/train.txt lists them all.
set -euo pipefail
out="${1:?usage: scripts/pseudo-label.sh OUT_DIR}"
scans="$(realpath "${SCANS:-../shared/data/kitti/testing}")"
model="${MODEL:-models/complex-yolo-v1.onnx}"
keep="${KEEP:-0.5}"
ignore="${IGNORE:-0.25}"
classes="${CLASSES:-Car}"
bin="${CYOLO:-target/release/cyolo}"

mkdir -p "$out/label_2" "$out/ImageSets"
ln -sfn "$scans/velodyne" "$out/velodyne"
ln -sfn "$scans/calib" "$out/calib"
: >"$out/ImageSets/train.txt"
objects=0
unsure=0
for frame in "$scans"/velodyne/*.bin; do
  id="$(basename "$frame" .bin)"
  RUST_LOG=warn "$bin" detect "$frame" --model "$model" --format kitti \
    --calib "$scans/calib/$id.txt" --score "$ignore" |
    awk -v keep="$keep" -v classes=" $classes " '{
      score = $16; $16 = "";
      if (score + 0 < keep + 0 || index(classes, " " $1 " ") == 0) $1 = "DontCare";
      sub(/ +$/, ""); print
    }' >"$out/label_2/$id.txt"
  objects=$((objects + $(grep -vc '^DontCare' "$out/label_2/$id.txt" || true)))
  unsure=$((unsure + $(grep -c '^DontCare' "$out/label_2/$id.txt" || true)))
  echo "$id" >>"$out/ImageSets/train.txt"
done
echo "pseudo-labelled $(wc -l <"$out/ImageSets/train.txt") scans from $scans with $model:" \
  "$objects objects ($classes, score >= $keep), $unsure DontCare (score >= $ignore, the rest)"
