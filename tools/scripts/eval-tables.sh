#!/bin/sh
# Writes the evaluation tables docs/EVALUATION.md links: for each part count N whose bundle
# phasewise-Npart exists under MODEL, a report (markdown, one PNG per set, JSON rows) of interpolation and
# the bundle with the corrections none, land and track+land, online context phases (the default), and one
# of interpolation and the network alone with the reference protocol's centred context phases:
#
#   OUT/phasewise-Npart.md, OUT/phasewise-Npart.jsonl, OUT/phasewise-Npart_{seen,unseen}.png
#   OUT/phasewise-Npart_centered.md, OUT/phasewise-Npart_centered.jsonl, ...
#
# Usage: tools/scripts/eval-tables.sh CACHE [OUT]   (OUT defaults to docs/evaluation)
#
# CACHE: the dataset cache of docs/EVALUATION.md ("The current tables"); a BVH folder of the bandai profile
# works too (every clip is then test data). About an hour per bundle on 2 cores at every length.
# Environment (each optional):
#   PHASEWISE    the command to run (default: cargo run --release --quiet -p phasewise-tools --)
#   MODEL        folder holding the bundles (default: assets/models, the shipped ones)
#   PARTS        part counts to try (default: "1 2 5"; a missing bundle is skipped with a note)
#   SETS         --sets (default: seen,unseen)
#   LENGTHS      --lengths (default: 10,20,40,120,140,160)
#   MAX_WINDOWS  --max-windows (default: every window; the test of this script passes 2)
set -eu

if [ $# -lt 1 ] || [ $# -gt 2 ]; then
    echo "usage: tools/scripts/eval-tables.sh CACHE [OUT]" >&2
    exit 2
fi
data=$1
out=${2:-docs/evaluation}
phasewise=${PHASEWISE:-cargo run --release --quiet -p phasewise-tools --}
model=${MODEL:-assets/models}
parts=${PARTS:-1 2 5}
sets=${SETS:-seen,unseen}
lengths=${LENGTHS:-10,20,40,120,140,160}
limit=""
if [ -n "${MAX_WINDOWS:-}" ]; then
    limit="--max-windows $MAX_WINDOWS"
fi
if [ ! -e "$data" ]; then
    echo "error: $data does not exist; build the cache first (docs/EVALUATION.md, \"The current tables\")" >&2
    exit 1
fi
if [ ! -d "$out" ]; then
    echo "error: the output folder $out does not exist; create it first" >&2
    exit 1
fi

wrote=0
for n in $parts; do
    bundle="$model/phasewise-${n}part"
    if [ ! -f "$bundle/model.toml" ]; then
        echo "note: no bundle $bundle; skipping the ${n}-part tables" >&2
        continue
    fi
    # shellcheck disable=SC2086 # $phasewise and $limit are word lists on purpose
    $phasewise eval --data "$data" --model "$model" --sets "$sets" --lengths "$lengths" $limit \
        --methods interpolation,phasewise --parts "$n" --corrections none,land,track+land \
        --report "$out/phasewise-${n}part.md" --json >"$out/phasewise-${n}part.jsonl"
    # shellcheck disable=SC2086
    $phasewise eval --data "$data" --model "$model" --sets "$sets" --lengths "$lengths" $limit \
        --methods interpolation,phasewise --parts "$n" --context-phases centered \
        --report "$out/phasewise-${n}part_centered.md" --json >"$out/phasewise-${n}part_centered.jsonl"
    wrote=$((wrote + 1))
done
if [ "$wrote" -eq 0 ]; then
    echo "error: no bundle phasewise-Npart (N in $parts) under $model; pass MODEL=DIR" >&2
    exit 1
fi
