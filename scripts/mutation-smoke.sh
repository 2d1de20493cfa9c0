#!/usr/bin/env bash
# Bounded mutation smoke run (docs/testing.md): plants, one at a time, a few deliberate bugs
# where a silent one costs most, and requires the named tests to FAIL on each. A bug that
# the tests let through ("SURVIVED") fails the run; so does a pattern that no longer
# matches the source (the code moved: update the list below). Every file is restored on
# exit, also on failure or interrupt. Takes about 2-3 minutes on 2 cores (one rebuild of
# pgr, the register crate or the driver per mutant, then a few seconds of tests).
#
# Usage: scripts/mutation-smoke.sh
set -euo pipefail
cd "$(dirname "$0")/.."

# file | sed pattern (matched literally, first match in the file, all occurrences on the
# lines it names via the g flag) | replacement | cargo test arguments (one test binary and,
# after --, a name filter: only the tests that catch the bug run) | what the bug is
MUTANTS=(
  "pgr/src/emu/eval.rs|k.rne \&\& k.p <= 26 \&\& p.input|k.rne \&\& k.p <= 52 \&\& p.input|--workspace --test emu_exact -- mantissa_sweep|fast evaluator: float accumulators skip TwoSum up to p = 52 (the audit's mutation)"
  "pgr/src/prim/float/mod.rs|if k.rne \&\& k.p <= 26 \&\& self.input|if k.rne \&\& k.p <= 27 \&\& self.input|--workspace --test float_widths -- sums_next_to_midpoints|pg_float_accum: plain binary64 sums one bit too far (p = 27)"
  "iface/src/regs.rs|CRC32C_INIT, \&buf\[0..20\]|CRC32C_INIT, \&buf[0..16]|-p progrape-iface --lib -- dma_block|DMA block CRC over 16 header bytes instead of 20, writer and parser alike"
  "driver/src/board/results.rs|Ok(block) if block.header.results as usize != results =>|Ok(block) if false =>|--workspace --test mut_board -- another_result_count|a result block with another result count accepted as data"
)

BACKUP=""
FILE=""
restore() {
  if [[ -n "$BACKUP" && -f "$BACKUP" ]]; then
    cp "$BACKUP" "$FILE"
    rm -f "$BACKUP"
    BACKUP=""
  fi
}
trap restore EXIT INT TERM

survived=0
for m in "${MUTANTS[@]}"; do
  IFS='|' read -r FILE pat rep args what <<<"$m"
  BACKUP="$(mktemp)"
  cp "$FILE" "$BACKUP"
  sed -i "s/${pat}/${rep}/g" "$FILE"
  if cmp -s "$FILE" "$BACKUP"; then
    echo "mutation-smoke: pattern not found in $FILE (the code moved; update scripts/mutation-smoke.sh): $what" >&2
    exit 1
  fi
  start=$(date +%s)
  # shellcheck disable=SC2086
  if ! cargo test -q --no-run $args >/dev/null 2>&1; then
    echo "mutation-smoke: the mutant does not build (update the list): $what" >&2
    exit 1
  fi
  # shellcheck disable=SC2086
  if cargo test -q $args >/dev/null 2>&1; then
    echo "mutation-smoke: SURVIVED ($(( $(date +%s) - start )) s): $what [$FILE; cargo test $args]" >&2
    survived=$((survived + 1))
  else
    echo "mutation-smoke: caught ($(( $(date +%s) - start )) s): $what [cargo test $args]"
  fi
  restore
done
if (( survived > 0 )); then
  echo "mutation-smoke: $survived planted bug(s) survived the tests" >&2
  exit 1
fi
echo "mutation-smoke: all ${#MUTANTS[@]} planted bugs caught"
