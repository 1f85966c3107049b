#!/usr/bin/env bash
# Neutral soak: the synthetic actor shows only neutral behaviour (blinks, talking, head motion)
# for SECONDS per subject, as fast as the machine runs; every command is a false one. Prints the
# count per subject, by gesture, and the total.
#
#   scripts/soak.sh [--model DIR] [--profile FILE] [--calibrate S] [--seconds S] [--stage-seed N]
#                   [SUBJECT ...]
#
# Default: the shipped model, 100 s for each of the subjects 90000-90005 (10 minutes in all).
# --calibrate S: each run first calibrates S seconds on the resting face (`demo --calibrate`;
# its default, 5 s, when not given; 0: none). --stage-seed N: the actor's room (`demo
# --stage-seed`; default: the demo's seed's room, 7; an enrollment's own room is its --seed's,
# 0 by default). FACEPILOT_BIN picks the binary.
set -euo pipefail
cd "$(dirname "$0")/.."
model=models/default profile=() calibrate=() stage=() seconds=100 subjects=()
while [ $# -gt 0 ]; do
    case "$1" in
        --model) model="$2"; shift 2 ;;
        --profile) profile=(--profile "$2"); shift 2 ;;
        --calibrate) calibrate=(--calibrate "$2"); shift 2 ;;
        --seconds) seconds="$2"; shift 2 ;;
        --stage-seed) stage=(--stage-seed "$2"); shift 2 ;;
        -h|--help) sed -n 2,13p "$0"; exit 0 ;;
        *) subjects+=("$1"); shift ;;
    esac
done
[ ${#subjects[@]} -gt 0 ] || subjects=(90000 90001 90002 90003 90004 90005)
bin="${FACEPILOT_BIN:-${CARGO_TARGET_DIR:-target}/release/facepilot}"
[ -x "$bin" ] || cargo build --release --quiet
empty=$(mktemp)
trap 'rm -f "$empty"' EXIT
total=0
for s in "${subjects[@]}"; do
    out=$("$bin" demo --headless --fast --quiet --model "$model" "${profile[@]}" "${calibrate[@]}" "${stage[@]}" --subject "$s" \
        --duration "$seconds" --script "$empty")
    n=$(sed -n 's/.*false commands \([0-9]*\).*/\1/p' <<<"$out" | head -1)
    by=$(sed -n 's/^false commands by gesture: //p' <<<"$out")
    echo "subject $s: $n false commands in $seconds s${by:+ ($by)}"
    total=$((total + n))
done
echo "total: $total false commands in $((seconds * ${#subjects[@]})) s of neutral behaviour"
