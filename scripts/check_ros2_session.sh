#!/usr/bin/env bash
# facepilot's ROS 2 side as a user runs it, checked by an independent ROS 2 peer
# (scripts/check_ros2.py: PyPI eclipse-zenoh and rosbags' Jazzy types, in a virtual environment):
#  1. rmw_zenoh keys, the Python peer as the router: `sim --ros2` and `control --ros2` (the
#     synthetic actor performing scripts/ros2/drive.txt: FWD, IS, LT, RC) both connect to it; it
#     checks every key, hash, payload, attachment and token, each gesture's twist, and the hop.
#  2. bridge keys: `sim --ros2 --ros2-keys bridge`; the Python peer publishes ARM and a Twist as
#     zenoh-bridge-ros2dds would carry them, and sees odom move.
# Needs a binary built with `--features facepilot/ros2`.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${CARGO_TARGET_DIR:-target}/release/facepilot"
# The help is read whole before it is searched: `grep -q` in a pipe stops reading at the first
# match, and under pipefail the binary's failed write to the closed pipe failed this check.
help=$("$bin" sim --help 2>/dev/null || true)
if ! grep -q -- --zenoh-listen <<<"$help"; then
  echo "$bin was built without ROS 2: cargo build --release --workspace --all-targets --features facepilot/ros2" >&2
  exit 1
fi
venv="${FACEPILOT_ROS2_VENV:-$HOME/.cache/facepilot-ros2-venv}"
if ! "$venv/bin/python" -c "import zenoh, rosbags" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet eclipse-zenoh rosbags
fi
py="$venv/bin/python"
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
log="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$log"' EXIT
show_logs() { for f in "$log"/*.err; do echo "--- $f:" >&2; tail -20 "$f" >&2; done; }

# 1. rmw_zenoh keys, through the independent peer as the router.
ep="tcp/127.0.0.1:$(free_port)"
"$py" scripts/check_ros2.py --listen "$ep" --seconds 13 \
  --require /r0/cmd_vel,/r0/odom,/r1/odom,/tf,/r0/facepilot/command,/r0/facepilot/gesture --moving /r0 \
  >"$log/rmw.json" 2>"$log/check.err" &
check=$!
sleep 1
"$bin" sim --ros2 --armed --robots 2 --port 0 --zenoh-connect "$ep" --duration 14 >/dev/null 2>"$log/sim.err" &
pids+=($!)
sleep 1
"$bin" control --ros2 --namespace /r0 --zenoh-connect "$ep" --source synthetic --script scripts/ros2/drive.txt \
  --calibrate 0 --duration 9 --true-face 2>"$log/control.err" >/dev/null
status=0
wait $check || status=$?
cat "$log/rmw.json"
if [ $status -ne 0 ]; then show_logs; exit $status; fi
grep -E "→ [A-Z]+ " "$log/control.err" | sed 's/^/control: /'

# 2. bridge keys: the Python peer drives the simulator.
ep="tcp/127.0.0.1:$(free_port)"
"$bin" sim --ros2 --ros2-keys bridge --port 0 --zenoh-listen "$ep" --duration 8 >/dev/null 2>"$log/sim-bridge.err" &
pids+=($!)
sleep 1
if ! "$py" scripts/check_ros2.py --connect "$ep" --drive r0 --seconds 3; then show_logs; exit 1; fi
echo "ROS 2 sessions checked"
