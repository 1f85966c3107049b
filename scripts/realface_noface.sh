#!/usr/bin/env bash
# Real pictures without people, scored by `facepilot eval-video` as frames that show no face:
# scikit-image's data images (a cat, a horse, coffee, coins, text, bricks, the Moon…; its two
# pictures of people, `astronaut` and `camera`, left out), each shown for 1 s, played twice: as
# a 640×360 video (letterboxed, x264) and as the pictures themselves at their own sizes
# (`frames:DIR@1`). Prints, for each, the frames given a face box and the commands sent; both
# must be none (the real-face issue's target: a face in at most 5 % of the frames without one).
#
#   scripts/realface_noface.sh [--model DIR] [--calibrate S] [--keep DIR]
#
# Needs scikit-image for its pictures (`pip install scikit-image`; scripts/setup.sh does not
# install it: nothing else needs it). --keep DIR keeps the pictures, the video and the scores;
# FACEPILOT_BIN picks the binary.
set -euo pipefail
help_lines=13
needs_shared=0
# shellcheck source=scripts/realface_args.sh
source "$(dirname "$0")/realface_args.sh"
data=$(python3 -c 'import os, skimage; print(os.path.join(os.path.dirname(skimage.__file__), "data"))' 2>/dev/null) ||
    { echo "$name: needs scikit-image for its pictures (pip install scikit-image)" >&2; exit 1; }
mkdir -p "$dir/pictures"
python3 - "$data" "$dir/pictures" <<'EOF'
import os, sys
from PIL import Image
data, out = sys.argv[1:]
people = ("astronaut", "camera")
for f in sorted(os.listdir(data)):
    stem, ext = os.path.splitext(f)
    if ext.lower() in (".png", ".jpg") and stem not in people:
        Image.open(os.path.join(data, f)).convert("RGB").save(os.path.join(out, stem + ".png"))
EOF
n=$(find "$dir/pictures" -name '*.png' | wc -l)
[ "$n" -gt 0 ] || { echo "$name: no pictures in $data" >&2; exit 1; }
: >"$dir/list.txt"
for f in "$dir"/pictures/*.png; do printf "file '%s'\nduration 1\n" "$(realpath "$f")" >>"$dir/list.txt"; done
printf "file '%s'\n" "$(realpath "$f")" >>"$dir/list.txt" # the concat demuxer's last picture needs naming twice
ffmpeg -nostdin -loglevel error -y -f concat -safe 0 -i "$dir/list.txt" -r 30 \
    -vf "scale=640:360:force_original_aspect_ratio=decrease,pad=640:360:(ow-iw)/2:(oh-ih)/2,format=yuv420p" \
    -c:v libx264 -crf 20 "$dir/noface.mp4"
printf '0 %s none\n' "$n" >"$dir/labels.txt"
"$bin" eval-video --video "$dir/noface.mp4" --labels "$dir/labels.txt" --model "$model" --calibrate "$calibrate" \
    --json >"$dir/video.json" 2>"$dir/video.log" || { cat "$dir/video.log" >&2; exit 1; }
"$bin" eval-video --source "frames:$dir/pictures@1" --labels "$dir/labels.txt" --model "$model" --calibrate "$calibrate" \
    --json >"$dir/pictures.json" 2>"$dir/pictures.log" || { cat "$dir/pictures.log" >&2; exit 1; }
python3 - "$dir" "$n" <<'EOF'
import json, sys
d, n = sys.argv[1], sys.argv[2]
for run, what in [("video", "as a 640×360 video"), ("pictures", "at their own sizes")]:
    r = json.load(open(f"{d}/{run}.json"))
    cmds = ", ".join(f"{c['t_s']:.2f} s {c['command']}" for c in r["commands"]) or "none"
    share = 100 * r["faceless_found"] / max(r["faceless_frames"], 1)
    print(f"{n} pictures without people {what}: a face box on {r['faceless_found']}/{r['faceless_frames']} frames ({share:.1f} %); commands: {cmds}")
EOF
