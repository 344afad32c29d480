#!/usr/bin/env bash
# Builds every cargo-fuzz target in fuzz/ and runs each for SECONDS_PER_TARGET (default 60)
# on a scratch copy of its committed seeds (fuzz/corpus/<target>/), so a run never grows the
# committed corpus. Prints, per target, the executions (libFuzzer's
# stat::number_of_executed_units) and the coverage (cov: and ft: of the last status line);
# exits 1 when any target crashed, naming the crash artifact. Saved crashes
# (fuzz/regressions/<target>/) are replayed by `cargo test --test fuzz_replay`, not here:
# a known, unfixed bug would stop its target at once.
#
# Usage: scripts/fuzz.sh [SECONDS_PER_TARGET]
#
# Works on a stable toolchain: cargo-fuzz needs nightly flags (-Zsanitizer, sancov passes),
# which RUSTC_BOOTSTRAP=1 unlocks. Environment (all optional):
#   FUZZ_TARGETS         space-separated targets to run (default: all, from `cargo fuzz list`)
#   FUZZ_SANITIZER       address (default) or none
#   FUZZ_CODEGEN_UNITS   codegen units of the fuzz build (default 16: a faster build)
#   FUZZ_TARGET_DIR      cargo target dir of the fuzz build (default fuzz/target)
#   FUZZ_WORK_DIR        scratch corpora, logs and crash artifacts (default fuzz/work)
set -euo pipefail

secs="${1:-60}"
if ! [[ "$secs" =~ ^[0-9]+$ ]] || [ "$secs" -eq 0 ]; then
  echo "usage: $0 [SECONDS_PER_TARGET]" >&2
  exit 2
fi

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

export RUSTC_BOOTSTRAP=1
sanitizer="${FUZZ_SANITIZER:-address}"
cgu="${FUZZ_CODEGEN_UNITS:-16}"
target_dir="${FUZZ_TARGET_DIR:-$root/fuzz/target}"
work="${FUZZ_WORK_DIR:-$root/fuzz/work}"
fuzz_flags=(--sanitizer "$sanitizer" --codegen-units "$cgu" --target-dir "$target_dir")

start=$SECONDS
if ! cargo fuzz --version > /dev/null 2>&1; then
  echo "== installing cargo-fuzz"
  cargo install cargo-fuzz --locked
fi

if [ -n "${FUZZ_TARGETS:-}" ]; then
  read -r -a targets <<< "$FUZZ_TARGETS"
else
  mapfile -t targets < <(cargo fuzz list)
fi

echo "== building the fuzz targets (sanitizer $sanitizer, $cgu codegen units)"
cargo fuzz build "${fuzz_flags[@]}"
build_s=$((SECONDS - start))
echo "== build took ${build_s}s"

rm -rf "$work/corpus" "$work/artifacts"
mkdir -p "$work"
failed=()
summary=()
for t in "${targets[@]}"; do
  corpus="$work/corpus/$t"
  artifacts="$work/artifacts/$t"
  log="$work/$t.log"
  mkdir -p "$corpus" "$artifacts"
  if [ -d "fuzz/corpus/$t" ]; then
    cp -- "fuzz/corpus/$t"/* "$corpus"/
  fi
  echo "== $t: ${secs}s"
  t0=$SECONDS
  status=0
  cargo fuzz run "${fuzz_flags[@]}" "$t" "$corpus" -- \
    -max_total_time="$secs" -print_final_stats=1 -timeout=20 -rss_limit_mb=4096 \
    -artifact_prefix="$artifacts/" > "$log" 2>&1 || status=$?
  took=$((SECONDS - t0))
  execs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)"
  last="$(grep -E '^#[0-9]+' "$log" | grep 'cov: ' | tail -n 1 || true)"
  cov="$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<< "$last")"
  ft="$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<< "$last")"
  line="$(printf '%-16s execs %-10s cov %-6s ft %-6s %4ss' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "$took")"
  if [ "$status" -ne 0 ]; then
    artifact="$(sed -n 's/.*Test unit written to \(.*\)$/\1/p' "$log" | tail -n 1)"
    line="$line  FAILED (exit $status): ${artifact:-see $log}"
    failed+=("$t")
    grep -E -A1 'panicked at|ERROR: AddressSanitizer' "$log" | head -n 6 || true
  fi
  echo "$line"
  summary+=("$line")
done

echo
echo "== summary (${secs}s a target, build ${build_s}s, total $((SECONDS - start))s; logs in $work)"
printf '%s\n' "${summary[@]}"
if [ "${#failed[@]}" -gt 0 ]; then
  echo "== crashed: ${failed[*]} (minimise: RUSTC_BOOTSTRAP=1 cargo fuzz tmin ${fuzz_flags[*]} TARGET ARTIFACT)"
  exit 1
fi
