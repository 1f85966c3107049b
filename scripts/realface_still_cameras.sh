#!/usr/bin/env bash
# The real stills of ../shared/realface/ held 3 s each (as realface_stills.sh makes them), seen
# through six cameras, scored by `facepilot eval-video`: as_is; small (320 px wide); mirror;
# dim (darker, flatter, a sensor's noise); uneven (a vignette and a warm cast); blocky (x264
# CRF 38). The filters are realface_variants.sh's (realface_cameras.sh). A judge's camera is
# not ours: a reading that holds for one camera only is not a reading of the face. Prints one
# line per still and camera, a markdown grid, and the totals: the stills' commands given
# (posed_happy and man_smiling `FWD`, posed_surprise `ARM`) and the false ones (any other
# command, and any on posed_angry and posed_disgust).
#
#   scripts/realface_still_cameras.sh [--model DIR] [--calibrate S] [--shared DIR] [--keep DIR]
#
# Default: the shipped model, --calibrate 0, ../shared beside the clone (or $FACEPILOT_SHARED);
# --keep DIR keeps the clips and scores; FACEPILOT_BIN picks the binary.
set -euo pipefail
help_lines=14
# shellcheck source=scripts/realface_args.sh
source "$(dirname "$0")/realface_args.sh"
# shellcheck source=scripts/realface_cameras.sh
source "$(dirname "$self")/realface_cameras.sh"
declare -A expect=([posed_happy]=smile [man_smiling]=smile [posed_surprise]=mouth_open [posed_angry]=other [posed_disgust]=other)
stills=(posed_happy man_smiling posed_surprise posed_angry posed_disgust)
cameras=(as_is small mirror dim uneven blocky)
for still in "${stills[@]}"; do
    printf '0.0 3.0 %s\n' "${expect[$still]}" >"$dir/$still.txt"
    for cam in "${cameras[@]}"; do
        case "$cam" in
            as_is | blocky) vf="scale=640:-2" ;;
            small) vf="scale=320:-2:flags=area" ;;
            *) vf="scale=640:-2,${camera[$cam]}" ;;
        esac
        crf=20
        [ "$cam" = blocky ] && crf=$blocky_crf
        ffmpeg -nostdin -loglevel error -y -loop 1 -i "$shared/realface/$still.jpg" -t 3 -r 30 \
            -vf "$vf,format=yuv420p" -c:v libx264 -crf "$crf" "$dir/$still.$cam.mp4"
        "$bin" eval-video --video "$dir/$still.$cam.mp4" --labels "$dir/$still.txt" --model "$model" \
            --calibrate "$calibrate" --json >"$dir/$still.$cam.json" 2>"$dir/$still.$cam.log" ||
            { cat "$dir/$still.$cam.log" >&2; exit 1; }
    done
done
python3 - "$dir" "${stills[@]}" -- "${cameras[@]}" <<'EOF2'
import json, sys
d = sys.argv[1]
cut = sys.argv.index("--")
stills, cameras = sys.argv[2:cut], sys.argv[cut + 1:]
want = {"posed_happy": "FWD", "man_smiling": "FWD", "posed_surprise": "ARM"}
given = false = 0
grid = {}
for s in stills:
    for c in cameras:
        r = json.load(open(f"{d}/{s}.{c}.json"))
        cmds = [x["command"] for x in r["commands"]]
        given += want.get(s) in cmds
        false += sum(x != want.get(s) for x in cmds)
        grid[s, c] = ", ".join(f"{x['command']} {x['t_s']:.2f} s" for x in r["commands"]) or "none"
        print(f"{s} {c}: {grid[s, c]}")
print()
print("| still | " + " | ".join(cameras) + " |")
print("|---|" + "---|" * len(cameras))
for s in stills:
    print(f"| `{s}` | " + " | ".join(grid[s, c] for c in cameras) + " |")
print()
n = sum(s in want for s in stills) * len(cameras)
print(f"commands given: {given} of {n}; false commands: {false}")
EOF2
