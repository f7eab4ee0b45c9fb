#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 60), one after the other, starting from its committed seeds and
# its corpus, and prints the executions each ran and whether it found anything (libFuzzer's own count,
# stat::number_of_executed_units). Needs cargo-fuzz and a nightly compiler (or RUSTC_BOOTSTRAP=1 on stable).
#
#   fuzz/run-all.sh [SECONDS] [TARGET...]
set -uo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
shift || true
toolchain="${EHA_FUZZ_TOOLCHAIN:-+nightly}"
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(cargo $toolchain fuzz list)
cargo $toolchain fuzz build -s none >/dev/null || { echo "fuzz: build failed" >&2; exit 1; }
status=0
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  log=$(mktemp)
  cargo $toolchain fuzz run -s none "$t" "corpus/$t" "seeds/$t" -- -max_total_time="$secs" -print_final_stats=1 \
    >"$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -n 1)
  if [ $rc -eq 0 ]; then
    echo "$t: ${execs:-?} executions in ${secs} s, no finding"
  else
    status=1
    echo "$t: FINDING after ${execs:-?} executions (exit $rc); see fuzz/artifacts/$t/:"
    grep -E 'panicked|ERROR|SUMMARY' "$log" | head -n 5
  fi
  rm -f "$log"
done
exit $status
