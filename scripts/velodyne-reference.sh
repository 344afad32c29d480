#!/usr/bin/env bash
# Decode the shared Velodyne captures with the reference decoder (`velodyne-decoder` from
# PyPI) into third_party/velodyne-reference/, for the oracle test in tests/velodyne/.
# Idempotent: does nothing when the output is there. The only download is the package.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="$root/third_party/velodyne-reference"
data="${VELODYNE_DATA_DIR:-$root/../shared/data/velodyne}"
[ -f "$out/.done" ] && exit 0
if [ ! -f "$data/hdl32_example.pcap" ] || [ ! -f "$data/velodyne_example.pcap" ]; then
  echo "no Velodyne captures in $data: skipping the reference decode (the oracle test skips too)"
  exit 0
fi
site="$root/third_party/velodyne-decoder-site"
python3 -m pip install --quiet --disable-pip-version-check --target "$site" "velodyne-decoder==3.1.0"
run() { PYTHONPATH="$site" python3 "$root/scripts/velodyne_reference.py" "$@"; }
run "$data/hdl32_example.pcap" hdl-32e "$out/hdl32_example"
run "$data/velodyne_example.pcap" vlp-16 "$out/velodyne_example"
touch "$out/.done"
