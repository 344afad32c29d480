#!/usr/bin/env bash
# Fetch ONNX Runtime's shared library from its PyPI wheel into third_party/onnxruntime.
# Idempotent: does nothing when the library is already there. The only download is the wheel.
# Usage: scripts/setup-ort.sh [cpu|gpu]
set -euo pipefail
flavour="${1:-cpu}"
version="1.31.1"
root="$(cd "$(dirname "$0")/.." && pwd)"
dest="$root/third_party/onnxruntime"
[ "$flavour" = gpu ] && dest="$root/third_party/onnxruntime-gpu"
lib="$dest/libonnxruntime.so.$version"
if [ -f "$lib" ]; then
  exit 0
fi
package="onnxruntime"
[ "$flavour" = gpu ] && package="onnxruntime-gpu"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
  --platform manylinux_2_27_x86_64 --platform manylinux_2_28_x86_64 --platform manylinux2014_x86_64 \
  -d "$tmp" "$package==$version"
mkdir -p "$dest"
python3 - "$tmp" "$dest" <<'PY'
import pathlib, sys, zipfile
tmp, dest = map(pathlib.Path, sys.argv[1:])
wheel = next(tmp.glob("*.whl"))
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name.startswith("onnxruntime/capi/libonnxruntime"):
            target = dest / pathlib.Path(name).name
            target.write_bytes(z.read(name))
PY
ln -sf "libonnxruntime.so.$version" "$dest/libonnxruntime.so.1"
ln -sf "libonnxruntime.so.$version" "$dest/libonnxruntime.so"
echo "ONNX Runtime $version ($flavour) installed in $dest"
