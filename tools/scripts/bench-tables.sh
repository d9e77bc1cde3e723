#!/bin/sh
# Reruns the benchmarks docs/BENCHMARKS.md reports and writes each printed table to OUT/<what>.txt
# (gemm: SGEMM against matrixmultiply and the FMA peak; infer: frame latency and throughput against the
# roofline; train: seconds per training step against the FMA peak, then each stage's GEMM profile).
#
# Usage: tools/scripts/bench-tables.sh OUT [gemm] [infer] [train]   (default: all three)
#
# About 15 minutes on an idle 2-core machine; on a shared one, run it in a quiet window (the tables carry
# the probes of their own run, so fractions stay comparable, absolute figures do not).
# Environment (each optional):
#   PHASEWISE  the command to run (default: cargo run --release --quiet -p phasewise-tools --)
#   QUICK      1: each benchmark's --quick mode (seconds; the small config only), as the test of this script
#   REPEAT     --repeat (default 3; ignored with QUICK)
set -eu

if [ $# -lt 1 ]; then
    echo "usage: tools/scripts/bench-tables.sh OUT [gemm] [infer] [train]" >&2
    exit 2
fi
out=$1
shift
whats=${*:-gemm infer train}
phasewise=${PHASEWISE:-cargo run --release --quiet -p phasewise-tools --}
if [ "${QUICK:-0}" = 1 ]; then
    mode="--quick"
else
    mode="--repeat ${REPEAT:-3}"
fi
mkdir -p "$out"
for what in $whats; do
    case $what in
        gemm | infer | train) ;;
        *)
            echo "error: unknown benchmark \`$what\`; the benchmarks are gemm, infer, train" >&2
            exit 1
            ;;
    esac
    # Written whole or not at all: a failed run leaves the previous table.
    # shellcheck disable=SC2086 # $phasewise and $mode are word lists on purpose
    extra=""
    if [ "$what" = train ]; then
        extra="--gemm-profile" # where each stage's one-thread step spends its time, after the timings
    fi
    # shellcheck disable=SC2086
    $phasewise bench "$what" $mode $extra >"$out/$what.txt.tmp"
    mv "$out/$what.txt.tmp" "$out/$what.txt"
done
