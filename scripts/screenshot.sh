#!/usr/bin/env bash
# Screenshots of facepilot's three windows, under Xvfb with Mesa's software Vulkan (no GPU and no
# display needed; scripts/setup.sh --view installs both):
#   sim.png    `facepilot sim --view` while `control --source synthetic` drives it
#   gui.png    that `control --gui` window
#   demo.png   `facepilot demo`: the arena and the recognizer side by side
# Usage: scripts/screenshot.sh [OUT_DIR]   (default docs/screenshots)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs/screenshots}"
mkdir -p "$out"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/facepilot-target}"
command -v xvfb-run >/dev/null || { echo "xvfb-run is missing: run scripts/setup.sh --view" >&2; exit 1; }
cargo build --release -p facepilot
bin="$CARGO_TARGET_DIR/release/facepilot"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
port=$((7800 + RANDOM % 100))
# One X server for all three, large enough for two 1280×720 windows.
xvfb-run -a -s "-screen 0 2600x800x24" bash -c "
  set -e
  '$bin' sim --view --quiet --port $port --screenshot '$out/sim.png' --screenshot-after 16 &
  sim=\$!
  sleep 2
  '$bin' control --connect 127.0.0.1:$port --source synthetic --true-face --duration 30 --gui \
    --screenshot '$out/gui.png' --screenshot-after 12 > /dev/null
  wait \$sim
  '$bin' demo --no-log --screenshot '$out/demo.png' --screenshot-after 22 > /dev/null
"
ls -l "$out"/sim.png "$out"/gui.png "$out"/demo.png
