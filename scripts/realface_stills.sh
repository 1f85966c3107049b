#!/usr/bin/env bash
# The real stills of ../shared/realface/ as short videos, scored by `facepilot eval-video`: each
# still held for 3 s (a face that does not move: the frame-level reading of a real face the
# model never saw), and a copy that stays upright for 1 s, then rolls to 25° over 0.5 s and holds
# it (a real head roll, for `head_tilt` → `RC`). Prints one line per video and a markdown table.
#
#   scripts/realface_stills.sh [--model DIR] [--calibrate S] [--shared DIR] [--keep DIR]
#
# Default: the shipped model, --calibrate 0 (a still shows no resting face to calibrate on),
# ../shared beside the clone (or $FACEPILOT_SHARED). The videos are made with ffmpeg into a
# temporary folder (--keep DIR keeps them, with their labels and traces); FACEPILOT_BIN picks
# the binary. Expected readings: posed_happy and man_smiling `smile`, posed_surprise
# `mouth_open` (or `raise_eyebrows`: both are there), posed_angry and posed_disgust no gesture
# (`other`: drawn brows and pressed lips, a wrinkled nose), every rolled copy `head_tilt` once
# rolled. A frozen face has no onset, so a gesture it shows from the first frame fires once its
# probability clears the threshold.
set -euo pipefail
help_lines=16
# shellcheck source=scripts/realface_args.sh
source "$(dirname "$0")/realface_args.sh"
declare -A expect=([posed_happy]=smile [man_smiling]=smile [posed_surprise]=mouth_open [posed_angry]=other [posed_disgust]=other)
stills=(posed_happy man_smiling posed_surprise posed_angry posed_disgust)
for still in "${stills[@]}"; do
    img="$shared/realface/$still.jpg"
    ffmpeg -loglevel error -y -loop 1 -i "$img" -t 3 -r 30 -vf "scale=640:-2,format=yuv420p" -c:v libx264 -crf 20 "$dir/$still.mp4"
    ffmpeg -loglevel error -y -loop 1 -i "$img" -t 3.5 -r 30 \
        -vf "scale=640:-2,rotate='25*PI/180*clip((t-1)/0.5,0,1)':fillcolor=gray,format=yuv420p" -c:v libx264 -crf 20 "$dir/${still}_roll.mp4"
    printf '0.0 3.0 %s\n' "${expect[$still]}" >"$dir/$still.txt"
    printf '0.0 1.0 %s\n1.0 3.5 head_tilt\n' "${expect[$still]}" >"$dir/${still}_roll.txt"
    for v in "$still" "${still}_roll"; do
        "$bin" eval-video --video "$dir/$v.mp4" --labels "$dir/$v.txt" --model "$model" --calibrate "$calibrate" \
            --trace "$dir/$v.csv" --json >"$dir/$v.json" 2>"$dir/$v.log" || { cat "$dir/$v.log" >&2; exit 1; }
    done
done
python3 - "$dir" "${stills[@]}" <<'EOF'
import json, sys
d = sys.argv[1]
rows = []
for still in sys.argv[2:]:
    for v in [still, still + "_roll"]:
        r = json.load(open(f"{d}/{v}.json"))
        spans = []
        for s in r["spans"]:
            seen = s["with_top"] or 1
            top, share = s["top_class"] if s["top_class"] else ("-", 0)
            spans.append(f"{s['label']} {100 * s['top_right'] / seen:.0f} % (most often {top} {100 * share:.0f} %)")
        cmds = ", ".join(f"{c['command']} at {c['t_s']:.2f} s ({c['verdict']})" for c in r["commands"]) or "none"
        found = f"{r['face_found']}/{r['face_frames']}"
        rows.append((v, found, "; ".join(spans), cmds))
        print(f"{v}: face {found}; {'; '.join(spans)}; commands: {cmds}")
print()
print("| video | face found | frames read as the label | commands |")
print("|---|---|---|---|")
for v, found, spans, cmds in rows:
    print(f"| `{v}` | {found} | {spans} | {cmds} |")
EOF
