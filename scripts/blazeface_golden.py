#!/usr/bin/env python3
"""Makes the BlazeFace golden files for facepilot-vision's tests (run once; needs onnxruntime,
numpy and pillow: `scripts/setup.sh --bench` installs the first two). The input is a 128 x 128
crop around one face of rustface's test photo (already in the repo); the outputs are what
onnxruntime computes on the shipped ONNX, which our Rust forward pass must reproduce."""
import pathlib
import numpy as np
import onnxruntime as ort
from PIL import Image

crate = pathlib.Path(__file__).resolve().parent.parent / "crates/facepilot-vision"
photo = Image.open(crate / "tests/data/seetaface_test.png").convert("RGB")
crop = photo.crop((830, 205, 970, 345)).resize((128, 128), Image.BILINEAR)
crop.save(crate / "tests/data/blazeface_input.png")
x = np.asarray(crop, dtype=np.float32)[None] / 127.5 - 1.0
sess = ort.InferenceSession(str(crate / "assets/blazeface_front_128.onnx"), providers=["CPUExecutionProvider"])
outs = sess.run(["Identity:0", "Identity_1:0", "Identity_2:0", "Identity_3:0"], {"input:0": x})
scores = np.concatenate([outs[0][0], outs[1][0]], axis=0)  # [896, 1]
regs = np.concatenate([outs[2][0], outs[3][0]], axis=0)  # [896, 16]
golden = np.concatenate([scores, regs], axis=1).astype(np.float32)  # [896, 17]
np.save(crate / "tests/data/blazeface_golden.npy", golden)
best = scores[:, 0].argmax()
print("best anchor", best, "score", 1 / (1 + np.exp(-scores[best, 0])), "regs", regs[best, :4])
