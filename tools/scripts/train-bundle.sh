#!/bin/sh
# Trains a model bundle from a dataset cache, every stage in order (docs/TRAINING.md), and packs it:
#
#   OUT/pae             the body-part phase autoencoder; the cache is then labelled with it (in place)
#   OUT/context-phase   the estimator of the context frames' phases from those frames alone
#   OUT/moe             the BPMoE
#   OUT/sampler-base    the sampler on RSMT's 20-40-frame transitions, lr constant then decayed
#   OUT/sampler-long    its fine-tune on 20-160 frames with the first-frame, last-frame and root-path losses
#   OUT/phasewise-Npart the bundle (`phasewise infill --model OUT/phasewise-Npart`)
#
# Usage: tools/scripts/train-bundle.sh CACHE OUT    (prints the bundle's path; the stages log to stderr)
#
# Run it again after an interruption and it goes on where it stopped: a stage whose model.safetensors exists
# is skipped, and one with only a checkpoint continues with --resume (same options, same result). Every
# stage trains on the cache's train split only, so a style held out with `data build --holdout-style` stays
# unseen. On 2 cores the default schedule takes about 2.5 hours, most of it the sampler.
# Environment (each optional):
#   PHASEWISE        the command to run (default: cargo run --release --quiet -p phasewise-tools --)
#   PARTS            body parts: 1, 2 or 5 (default 2)
#   CONFIG           sampler and BPMoE size: small or paper (default small)
#   PAE_STEPS        phase autoencoder steps (default 3000)
#   CP_STEPS         context-phase estimator steps (default 6000)
#   MOE_STEPS        BPMoE steps (default 2400)
#   BASE_STEPS       sampler steps on 20-40 frames (default 13000)
#   BASE_DECAY_FROM  where its lr starts to fall linearly to 1e-5 (default 10000)
#   LONG_STEPS       fine-tune steps on 20-160 frames (default 2000)
#   LONG_DECAY_FROM  where the fine-tune's lr (1e-4) starts to fall to 1e-5 (default 1000)
#   LONG_MAX_LEN     the fine-tune's longest transition, frames (default 160)
set -eu

if [ $# -ne 2 ]; then
    echo "usage: tools/scripts/train-bundle.sh CACHE OUT" >&2
    exit 2
fi
data=$1
out=$2
phasewise=${PHASEWISE:-cargo run --release --quiet -p phasewise-tools --}
parts=${PARTS:-2}
config=${CONFIG:-small}
pae_steps=${PAE_STEPS:-3000}
cp_steps=${CP_STEPS:-6000}
moe_steps=${MOE_STEPS:-2400}
base_steps=${BASE_STEPS:-13000}
base_decay=${BASE_DECAY_FROM:-10000}
long_steps=${LONG_STEPS:-2000}
long_decay=${LONG_DECAY_FROM:-1000}
long_max=${LONG_MAX_LEN:-160}
if [ ! -f "$data" ]; then
    echo "error: no dataset cache at $data; build one first with \`phasewise data build\` (docs/TRAINING.md)" >&2
    exit 1
fi
mkdir -p "$out"
# Everything the stages print goes to stderr; stdout gets the bundle's path alone.
exec 3>&1 1>&2

# resume DIR: prints --resume when DIR holds a checkpoint to continue from.
resume() {
    if [ -f "$1/checkpoint.safetensors" ]; then echo "--resume"; fi
}
# done DIR: true when the stage in DIR finished.
done_stage() {
    [ -f "$1/model.safetensors" ]
}
say() {
    echo "train-bundle: $*" >&2
}

# shellcheck disable=SC2046,SC2086 # $phasewise is a word list; $(resume) is empty or one word
if ! done_stage "$out/pae"; then
    say "phase autoencoder, $parts parts, $pae_steps steps"
    $phasewise train phase --parts "$parts" --data "$data" -o "$out/pae" --steps "$pae_steps" $(resume "$out/pae")
    rm -f "$out/pae/labelled"
fi
# The labels go into the cache: a marker says they are this autoencoder's.
if [ ! -f "$out/pae/labelled" ]; then
    say "labelling $data with $out/pae"
    # shellcheck disable=SC2086
    $phasewise train phase --parts "$parts" --data "$data" --label-only --model "$out/pae"
    touch "$out/pae/labelled"
fi
if ! done_stage "$out/context-phase"; then
    say "context-phase estimator, $cp_steps steps"
    # shellcheck disable=SC2046,SC2086
    $phasewise train context-phase --data "$data" --pae "$out/pae" -o "$out/context-phase" --steps "$cp_steps" \
        $(resume "$out/context-phase")
fi
if ! done_stage "$out/moe"; then
    say "BPMoE ($config), $moe_steps steps"
    # shellcheck disable=SC2046,SC2086
    $phasewise train moe --data "$data" --parts "$parts" --config "$config" -o "$out/moe" --steps "$moe_steps" \
        $(resume "$out/moe")
fi
# Half the fine-tune's chunks are 41-160-frame transitions (only when it reaches past 40).
share=""
if [ "$long_max" -gt 40 ]; then share="--long-share 0.5"; fi
losses="--context-phase $out/context-phase --first-frame-weight 1"
if ! done_stage "$out/sampler-base"; then
    say "sampler ($config) on 20-40 frames, $base_steps steps"
    # shellcheck disable=SC2046,SC2086
    $phasewise train sampler --data "$data" --moe "$out/moe" --config "$config" -o "$out/sampler-base" \
        $losses --last-frame-weight 4 --root-weight 1 --steps "$base_steps" \
        --decay-from "$base_decay" --decay-until "$base_steps" $(resume "$out/sampler-base")
fi
if ! done_stage "$out/sampler-long"; then
    say "sampler fine-tune on 20-$long_max frames, $long_steps steps"
    # shellcheck disable=SC2046,SC2086
    $phasewise train sampler --data "$data" --moe "$out/moe" --config "$config" -o "$out/sampler-long" \
        --init-from "$out/sampler-base" --max-len "$long_max" $share --curriculum-steps 0 \
        $losses --last-frame-weight 8 --root-weight 2 --lr 1e-4 --steps "$long_steps" \
        --decay-from "$long_decay" --decay-until "$long_steps" --final-lr 1e-5 $(resume "$out/sampler-long")
fi
say "packing $out/phasewise-${parts}part"
# shellcheck disable=SC2086
$phasewise bundle --pae "$out/pae" --context-phase "$out/context-phase" --moe "$out/moe" \
    --sampler "$out/sampler-long" -o "$out/phasewise-${parts}part"
echo "$out/phasewise-${parts}part" >&3
