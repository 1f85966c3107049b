#!/usr/bin/env bash
# A real face leaving the frame, entering it, and cut away, made with ffmpeg from the shared
# video (../shared/realface/cry_laugh.mp4) and scored by `facepilot eval-video`:
#   leave: her laugh (from 11.5 s) for 3 s, then the picture slides out to the left at 600 px/s
#          over a background of the video's own wall (her face is out of view from 3.95 s);
#   enter: 2 s of that wall, then her crying with a hand over her mouth (from 3 s) slides in
#          from the left at 600 px/s (her face shows from 2.12 s): any command is unintended;
#   cut:   5 s of her laugh, 2 s of black, 3 s more (the test's cut).
# Prints one line per clip: face found, spans with their command, false commands, face lost →
# STOP, the commands.
#
#   scripts/realface_moves.sh [--model DIR] [--calibrate S] [--shared DIR] [--keep DIR]
#
# Default: the shipped model, --calibrate 0, ../shared beside the clone (or $FACEPILOT_SHARED);
# --keep DIR keeps the clips, labels, traces and scores; FACEPILOT_BIN picks the binary.
set -euo pipefail
help_lines=15
# shellcheck source=scripts/realface_args.sh
source "$(dirname "$0")/realface_args.sh"
v="$shared/realface/cry_laugh.mp4"
[ -f "$v" ] || { echo "realface_moves.sh: no $v (give --shared DIR)" >&2; exit 1; }
ff() { ffmpeg -nostdin -loglevel error -y "$@"; }

# The wall: the left 230 px of a frame (no hair there), mirrored and repeated to 640 px.
ff -ss 13 -i "$v" -frames:v 1 "$dir/frame.png"
ff -i "$dir/frame.png" -filter_complex "[0]crop=230:360:0:0,split=3[a][b][d];[b]hflip[c];[a][c][d]hstack=3,crop=640:360:0:0" "$dir/wall.png"
ff -loop 1 -i "$dir/wall.png" -ss 11.5 -t 6 -i "$v" \
    -filter_complex "[0][1:v]overlay=x='-max(0,(t-3)*600)':y=0:shortest=1,format=yuv420p" -r 30 -c:v libx264 -crf 20 "$dir/leave.mp4"
printf '0.0 3.0 smile\n3.0 3.95 other\n3.95 6.0 none\n' >"$dir/leave.txt"
ff -loop 1 -i "$dir/wall.png" -ss 3 -t 8 -i "$v" \
    -filter_complex "[1:v]setpts=PTS-STARTPTS+2/TB[v];[0][v]overlay=x='-max(0,640-(t-2)*600)':y=0:eof_action=pass,trim=0:9,format=yuv420p" \
    -r 30 -c:v libx264 -crf 20 "$dir/enter.mp4"
printf '0.0 2.12 none\n2.12 9.0 other\n' >"$dir/enter.txt"
ff -ss 11 -t 5 -i "$v" -f lavfi -t 2 -i "color=black:s=640x360:r=24000/1001" -ss 16 -t 3 -i "$v" \
    -filter_complex "[0:v]setpts=PTS-STARTPTS,format=yuv420p[a];[1:v]format=yuv420p[b];[2:v]setpts=PTS-STARTPTS,format=yuv420p[c];[a][b][c]concat=n=3:v=1:a=0[v]" \
    -map "[v]" -c:v libx264 "$dir/cut.mp4"
printf '0 5 smile\n5 7 none\n7 10 smile\n' >"$dir/cut.txt"

for clip in leave enter cut; do
    "$bin" eval-video --video "$dir/$clip.mp4" --labels "$dir/$clip.txt" --model "$model" --calibrate "$calibrate" \
        --trace "$dir/$clip.csv" --json >"$dir/$clip.json" 2>"$dir/$clip.log" || { cat "$dir/$clip.log" >&2; exit 1; }
done
python3 - "$dir" <<'EOF'
import json, sys
d = sys.argv[1]
for clip in ["leave", "enter", "cut"]:
    r = json.load(open(f"{d}/{clip}.json"))
    lost = [s["face_lost_s"] for s in r["spans"] if s.get("face_lost_s") is not None]
    lost = ", ".join("none" if x == float("inf") else f"{1000 * x:.0f} ms" for x in lost) or "—"
    faceless = f"{r['faceless_found']}/{r['faceless_frames']}" if r["faceless_frames"] else "—"
    cmds = ", ".join(f"{c['t_s']:.2f} s {c['command']} ({c['verdict']})" for c in r["commands"]) or "none"
    print(f"{clip}: face found {r['face_found']}/{r['face_frames']} (faceless frames with a box {faceless}); "
          f"spans {r['gesture_spans_hit']}/{r['gesture_spans']}; false {r['unintended'] + r['wrong_class']} "
          f"({r['unintended']} unintended + {r['wrong_class']} wrong class); face lost → STOP {lost}; commands: {cmds}")
EOF
