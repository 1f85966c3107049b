#!/usr/bin/env bash
# #22's synthetic figures for a list of subjects: each is enrolled once (`enroll --source
# synthetic:ID`, the default session and training, no try round), its personal model tested on
# the 44-gesture script with another seed than enrollment's, then given SECONDS of that subject's
# neutral behaviour (scripts/soak.sh: every command there is a false one) in the enrollment's
# room, as the script is. Prints one line per subject as it goes and a markdown table at the end.
#
#   scripts/enroll_figures.sh [--seed N] [--seconds S] [--other-room N] [--script FILE]
#                             [--keep DIR] SUBJECT ...
#
# --seed: the enrollment's seed (the actor's session, its room and the training; default 0).
# --seconds: the soak (default 600, 0: none).
# --other-room N: a second soak, as long, in the room of stage seed N (the demo's own: 7).
# --script: the test (default scripts/enroll/script44.txt, played with --seed 7 --stage-seed
# at the enrollment's seed).
# --keep DIR: keep each personal model as DIR/ID, with its recorded session (~300 MB; default: a
# temporary folder, deleted at the end). FACEPILOT_BIN picks the binary.
# About 6 minutes a subject on 2 cores with the 600 s soak.
set -euo pipefail
cd "$(dirname "$0")/.."
seed=0 seconds=600 other="" script=scripts/enroll/script44.txt keep="" subjects=()
while [ $# -gt 0 ]; do
    case "$1" in
        --seed) seed="$2"; shift 2 ;;
        --seconds) seconds="$2"; shift 2 ;;
        --other-room) other="$2"; shift 2 ;;
        --script) script="$2"; shift 2 ;;
        --keep) keep="$2"; shift 2 ;;
        -h|--help) sed -n 2,18p "$0"; exit 0 ;;
        -*) echo "enroll_figures.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) subjects+=("$1"); shift ;;
    esac
done
[ ${#subjects[@]} -gt 0 ] || { echo "enroll_figures.sh: give at least one subject id (see --help)" >&2; exit 2; }
[ -f "$script" ] || { echo "enroll_figures.sh: no script $script" >&2; exit 1; }
bin="${FACEPILOT_BIN:-${CARGO_TARGET_DIR:-target}/release/facepilot}"
[ -x "$bin" ] || cargo build --release --quiet
if [ -n "$keep" ]; then dir="$keep"; mkdir -p "$dir"; else dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT; fi
# The false commands of SECONDS at rest in the room of stage seed $1 ($model, subject $s).
soak_in() {
    FACEPILOT_BIN="$bin" scripts/soak.sh --model "$model" --seconds "$seconds" --stage-seed "$1" "$s" |
        sed -n 's/^subject [0-9]*: \([0-9]*\) false commands.*/\1/p'
}
rows=()
for s in "${subjects[@]}"; do
    model="$dir/$s"
    "$bin" enroll --source "synthetic:$s" --out "$model" --seed "$seed" --no-try --quiet --json >"$dir/$s.enroll.json"
    "$bin" demo --headless --fast --quiet --model "$model" --subject "$s" --seed 7 --stage-seed "$seed" \
        --script "$script" --json "$dir/$s.script.json" >/dev/null
    soak="—"
    if [ "$seconds" -gt 0 ]; then
        soak=$(soak_in "$seed")
        [ -z "$other" ] || soak="$soak; room $other: $(soak_in "$other")"
    fi
    row=$(python3 - "$dir/$s.enroll.json" "$dir/$s.script.json" "$s" "$soak" <<'PY'
import json, sys
enroll, test = (json.load(open(p)) for p in sys.argv[1:3])
subject, soak = sys.argv[3:5]
false = test["false_commands"]
by = ", ".join(f"`{g}` {n}" for g, n in sorted(test.get("false_by_gesture", {}).items()))
missed = test.get("missed", 0)
print(f"| {subject} | {enroll['train_seconds']:.0f} s, best epoch {enroll['best_epoch']} of {enroll['epochs']} "
      f"| {100 * test['executed_ratio']:.1f} % of {test['gestures_performed']} ({missed} missed), "
      f"{false} false{' (' + by + ')' if by else ''} | {soak} |")
PY
)
    echo "$row"
    rows+=("$row")
done
echo
echo "| subject | training | script (seed 7) | false in ${seconds} s at rest (its room${other:+; another}) |"
echo "|---|---|---|---|"
printf '%s\n' "${rows[@]}"
