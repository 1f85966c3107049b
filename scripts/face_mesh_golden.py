#!/usr/bin/env python3
"""Makes the face mesh golden files for facepilot-vision's tests (run once; needs
`pip install ai-edge-litert pillow numpy`). The input is a 192 x 192 crop around one face of
rustface's test photo (already in the repo); the outputs are what LiteRT computes on the shipped
face_landmark.tflite, which our Rust forward pass must reproduce: the 468 points (x, y, z) and
then the face flag's logit, 1405 values."""
import pathlib
import numpy as np
from ai_edge_litert.interpreter import Interpreter
from PIL import Image

crate = pathlib.Path(__file__).resolve().parent.parent / "crates/facepilot-vision"
photo = Image.open(crate / "tests/data/seetaface_test.png").convert("RGB")
crop = photo.crop((846, 226, 946, 326)).resize((192, 192), Image.BILINEAR)
crop.save(crate / "tests/data/face_mesh_input.png")
it = Interpreter(str(crate / "assets/face_landmark.tflite"), num_threads=1)
it.allocate_tensors()
it.set_tensor(it.get_input_details()[0]["index"], np.asarray(crop, np.float32)[None] / 255.0)
it.invoke()
outs = {o["shape"][-1]: it.get_tensor(o["index"]).ravel() for o in it.get_output_details()}
golden = np.concatenate([outs[1404], outs[1]]).astype(np.float32)
np.save(crate / "tests/data/face_mesh_golden.npy", golden)
print("face flag", 1 / (1 + np.exp(-golden[-1])), "eye corners", golden[33 * 3:33 * 3 + 2], golden[263 * 3:263 * 3 + 2])
