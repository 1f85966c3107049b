#!/usr/bin/env bash
# The face mesh's cost, ours beside LiteRT's in one run: LiteRT (1 thread, XNNPACK) on the golden
# input, then `facepilot bench detector`, whose last line times our forward pass on each crop the
# front end finds (sampling the frame included).
#
#   scripts/face_mesh_bench.sh [SUBJECTS]
#
# Needs the release binary and python3 with `pip install ai-edge-litert pillow numpy`.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${FACEPILOT_BIN:-${CARGO_TARGET_DIR:-target}/release/facepilot}"
[ -x "$bin" ] || { echo "face_mesh_bench: build first: cargo build --release" >&2; exit 1; }
python3 - 2> >(grep -v XNNPACK >&2) <<'PY'
import time
import numpy as np
from ai_edge_litert.interpreter import Interpreter
from PIL import Image
crate = "crates/facepilot-vision"
it = Interpreter(f"{crate}/assets/face_landmark.tflite", num_threads=1)
it.allocate_tensors()
x = np.asarray(Image.open(f"{crate}/tests/data/face_mesh_input.png").convert("RGB"), np.float32)[None] / 255.0
inp = it.get_input_details()[0]["index"]
ms = []
for i in range(330):
    t = time.perf_counter()
    it.set_tensor(inp, x)
    it.invoke()
    if i >= 30:
        ms.append((time.perf_counter() - t) * 1e3)
print(f"LiteRT face mesh, 1 thread: {np.mean(ms):.2f} ms mean, {np.median(ms):.2f} ms p50 (300 runs)")
PY
"$bin" bench detector --subjects "${1:-5}"
