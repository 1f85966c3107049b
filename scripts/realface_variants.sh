#!/usr/bin/env bash
# The shared video (../shared/realface/cry_laugh.mp4) as other cameras would give it, made with
# ffmpeg and scored by `facepilot eval-video` with its own labels: a judge's recordings come from
# cameras we don't know, so the path must not depend on this file's 640×360, 23.98 FPS, its
# light or its compression.
#   as_is     the file itself
#   hd        scaled up to 1920×1080 (a full-HD webcam)
#   small     scaled down to 320×180 (her face ~60 px wide)
#   mirror    flipped left to right (what a webcam preview shows)
#   dim       darker, flatter and with a sensor's moving noise (a dim room)
#   uneven    a vignette and a warm cast (one lamp to the side)
#   portrait  a 3:4 crop around her, scaled to 480×640 (a phone held upright, close)
#   fps15     at 15 FPS (a slow webcam); fps60: at 60 FPS (every frame doubled)
#   blocky    heavy compression (x264 CRF 38: a video call)
#   frames    a JPEG folder extracted at 25 FPS, read by `--source frames:DIR@25`
# Prints one line per variant: face found, spans with their command, false commands (unintended
# + wrong class), the laughs' delay, the commands; then a markdown table.
#
#   scripts/realface_variants.sh [--model DIR] [--calibrate S] [--shared DIR] [--keep DIR]
#
# Default: the shipped model, --calibrate 0, ../shared beside the clone (or $FACEPILOT_SHARED);
# --keep DIR keeps the clips, traces and scores; FACEPILOT_BIN picks the binary.
set -euo pipefail
help_lines=21
# shellcheck source=scripts/realface_args.sh
source "$(dirname "$0")/realface_args.sh"
v="$shared/realface/cry_laugh.mp4"
labels="$shared/realface/labels.txt"
[ -f "$v" ] || { echo "realface_variants.sh: no $v (give --shared DIR)" >&2; exit 1; }
ff() { ffmpeg -nostdin -loglevel error -y -i "$v" "$@"; }
enc=(-pix_fmt yuv420p -c:v libx264 -crf 20 -an)

# shellcheck source=scripts/realface_cameras.sh
source "$(dirname "$self")/realface_cameras.sh"
declare -A filter=(
    [hd]="scale=1920:1080:flags=bicubic"
    [small]="scale=320:180:flags=area"
    [mirror]="${camera[mirror]}"
    [dim]="${camera[dim]}"
    [uneven]="${camera[uneven]}"
    [portrait]="crop=270:360:320:0,scale=480:640:flags=bicubic"
    [fps15]="fps=15"
    [fps60]="fps=60"
)
variants=(as_is hd small mirror dim uneven portrait fps15 fps60 blocky frames)
for name in "${variants[@]}"; do
    src="video:$dir/$name.mp4"
    case "$name" in
        as_is) src="video:$v" ;;
        blocky) ff -c:v libx264 -crf "$blocky_crf" -pix_fmt yuv420p -an "$dir/$name.mp4" ;;
        frames) mkdir -p "$dir/frames"; ff -vf fps=25 -q:v 3 "$dir/frames/%05d.jpg"; src="frames:$dir/frames@25" ;;
        *) ff -vf "${filter[$name]}" "${enc[@]}" "$dir/$name.mp4" ;;
    esac
    "$bin" eval-video --source "$src" --labels "$labels" --model "$model" --calibrate "$calibrate" \
        --trace "$dir/$name.csv" --json >"$dir/$name.json" 2>"$dir/$name.log" || { cat "$dir/$name.log" >&2; exit 1; }
done
python3 - "$dir" "${variants[@]}" <<'EOF'
import json, sys
d = sys.argv[1]
rows = []
for name in sys.argv[2:]:
    r = json.load(open(f"{d}/{name}.json"))
    laughs = [s for s in r["spans"] if s["label"] == "smile"]
    delay = " / ".join("—" if s["latency_s"] is None else f"{s['latency_s']:.2f} s" for s in laughs)
    cmds = ", ".join(f"{c['t_s']:.2f} s {c['command']} ({c['verdict']})" for c in r["commands"]) or "none"
    found = f"{r['face_found']}/{r['face_frames']}"
    spans = f"{r['gesture_spans_hit']} of {r['gesture_spans']}"
    false = f"{r['unintended'] + r['wrong_class']} ({r['unintended']} + {r['wrong_class']})"
    rows.append((name, found, spans, false, delay, cmds))
    print(f"{name}: face {found}; spans {spans}; false {false}; laughs {delay}; commands: {cmds}")
print()
print("| variant | face found | spans with their command | false (unintended + wrong) | laughs' delay | commands |")
print("|---|---|---|---|---|---|")
for row in rows:
    print("| `" + row[0] + "` | " + " | ".join(row[1:]) + " |")
EOF
