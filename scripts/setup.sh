#!/usr/bin/env bash
# Installs what facepilot needs beyond the Rust toolchain, on Debian. Safe to run again.
#   scripts/setup.sh            the core: a C compiler, python3, ffmpeg (`--source video:FILE`), the
#                               PyPI `mcap` reader (scripts/check_mcap.py reads our recordings with it),
#                               and PyPI's eclipse-zenoh and rosbags (scripts/check_ros2.py reads our
#                               ROS 2 topics with them)
#   scripts/setup.sh --bench    also ONNX Runtime + NumPy, for `facepilot bench model`'s anchor
#   scripts/setup.sh --camera   also libclang-dev (and V4L headers) for `--features camera`
#   scripts/setup.sh --view     also what the windows need to run here: X client libraries, the
#                               Vulkan loader, Xvfb and Mesa's software Vulkan (no GPU, no display)
set -euo pipefail
need=()
command -v cc >/dev/null || need+=(build-essential)
command -v python3 >/dev/null || need+=(python3 python3-pip)
command -v pkg-config >/dev/null || need+=(pkg-config)
command -v ffmpeg >/dev/null || need+=(ffmpeg)
command -v openssl >/dev/null || need+=(openssl)   # the ROS 2 TLS test makes its certificates
if [ ${#need[@]} -gt 0 ]; then
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y "${need[@]}"
fi
python3 -c "import mcap" 2>/dev/null || python3 -m pip install --quiet mcap
python3 -c "import zenoh, rosbags" 2>/dev/null || python3 -m pip install --quiet eclipse-zenoh rosbags
if [ "${1:-}" = "--camera" ]; then
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update
  $sudo_cmd apt-get install -y libclang-dev libv4l-dev
fi
if [ "${1:-}" = "--view" ]; then
  sudo_cmd=""; [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  if ! command -v xvfb-run >/dev/null || ! ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1; then
    $sudo_cmd apt-get update
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y xvfb xauth mesa-vulkan-drivers libvulkan1 \
      libx11-6 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0
  fi
fi
if [ "${1:-}" = "--bench" ]; then
  python3 -m pip install --quiet onnxruntime numpy
fi
echo "setup done"
