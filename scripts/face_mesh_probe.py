#!/usr/bin/env python3
"""Drawn and real faces in the geometry of MediaPipe's face mesh (research, issue 21).

Runs MediaPipe's face landmark model (`face_landmark.tflite`, 468 points) on the crops our
recognizer sees, measures five ratios of the mesh (mouth width, mouth opening, brow height,
eye opening, mouth-corner lift, each over the distance between the outer eye corners), fits a
nearest-centroid classifier on drawn faces alone (`facepilot gen` clips, each at its apex) and
reads real crops with it (`eval-video --crops`). It asks one question: do drawn and real faces
meet in this geometry, where they do not in pixels? Nothing here ships: scripts/face_mesh_probe.sh
fetches the model and makes the crops, see docs/research/face-mesh.md.

    face_mesh_probe.py --mesh FILE --drawn GEN_DIR [--video CROPS LABELS] [--still NAME CROPS]...
"""
import argparse
import collections
import glob
import os
import time

import numpy as np
from PIL import Image
from ai_edge_litert.interpreter import Interpreter

NAMES = ["mouth_w", "mouth_open", "brow", "eye_open", "corner_lift"]
FPS = 30.0  # eval-video writes one crop per frame of its 30 FPS clock


class Mesh:
    def __init__(self, path):
        self.it = Interpreter(path, num_threads=1)
        self.it.allocate_tensors()
        self.inp = self.it.get_input_details()[0]["index"]
        outs = self.it.get_output_details()
        self.lm = next(o["index"] for o in outs if o["shape"][-1] == 1404)
        self.flag = next(o["index"] for o in outs if o["shape"][-1] == 1)

    def run(self, png):
        """The 468 points (x, y, z in the 192-pixel input) and the face-presence probability."""
        im = Image.open(png).convert("RGB").resize((192, 192), Image.BILINEAR)
        self.it.set_tensor(self.inp, np.asarray(im, np.float32)[None] / 255.0)
        self.it.invoke()
        flag = 1.0 / (1.0 + np.exp(-self.it.get_tensor(self.flag).ravel()[0]))
        return self.it.get_tensor(self.lm).reshape(468, 3), flag


def ratios(lm):
    """Five ratios of the mesh over the outer eye corners' distance (points 33 and 263)."""
    def dist(a, b):
        return np.linalg.norm(lm[a, :2] - lm[b, :2])
    iod = dist(33, 263)
    mouth_w = dist(61, 291) / iod  # the mouth's corners
    mouth_open = dist(13, 14) / iod  # the inner lips' middles
    brow = ((lm[159, 1] - lm[105, 1]) + (lm[386, 1] - lm[334, 1])) / 2 / iod  # upper lid to mid brow
    eye_open = (dist(159, 145) + dist(386, 374)) / 2 / iod
    corner_lift = ((lm[13, 1] + lm[14, 1]) / 2 - (lm[61, 1] + lm[291, 1]) / 2) / iod
    return np.array([mouth_w, mouth_open, brow, eye_open, corner_lift])


def frames(folder):
    return sorted(glob.glob(os.path.join(folder, "*.png")))


def fmt(v):
    return " ".join(f"{x:6.3f}" for x in v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", required=True, help="face_landmark.tflite")
    ap.add_argument("--drawn", required=True, help="a `facepilot gen` folder")
    ap.add_argument("--video", nargs=2, metavar=("CROPS", "LABELS"), help="eval-video --crops of a labelled recording")
    ap.add_argument("--still", nargs=2, action="append", default=[], metavar=("NAME", "CROPS"))
    ap.add_argument("--brow-offset", type=float, default=0.0,
                    help="added to every drawn brow height before the centroids are fitted (a renderer that drew the resting brow higher)")
    a = ap.parse_args()
    mesh = Mesh(a.mesh)

    # Drawn faces: each clip at its apex (the frame farthest from its first, in the clip's own
    # spread), a resting clip at its middle.
    X, Y, flags = [], [], collections.defaultdict(list)
    t0 = time.perf_counter()
    n = 0
    for cls in sorted(os.listdir(a.drawn)):
        for clip in sorted(glob.glob(os.path.join(a.drawn, cls, "*"))):
            if not os.path.isdir(clip):
                continue
            runs = [mesh.run(f) for f in frames(clip)]
            n += len(runs)
            F = np.array([ratios(lm) for lm, _ in runs])
            flags[cls] += [f for _, f in runs]
            k = len(F) // 2 if cls == "neutral" else int(np.argmax(np.abs((F - F[0]) / (F.std(0) + 1e-6)).sum(1)))
            X.append(F[k] + np.array([0, 0, a.brow_offset, 0, 0]))
            Y.append(cls)
    per_frame_ms = (time.perf_counter() - t0) / max(n, 1) * 1e3
    X, Y = np.array(X), np.array(Y)
    classes = sorted(set(Y))
    mu = np.array([X[Y == c].mean(0) for c in classes])
    sd = X.std(0)

    def read(f):
        return classes[int(np.argmin((((f - mu) / sd) ** 2).sum(1)))]

    if a.brow_offset:
        print(f"drawn brows raised by {a.brow_offset} before fitting")
    print(f"drawn faces: {len(X)} clips, {n} frames, {per_frame_ms:.1f} ms a frame (LiteRT, 1 thread, with PNG decoding)")
    print(f"{'class':15s} {'  '.join(NAMES)}   face flag (median, min)")
    for c, m in zip(classes, mu):
        print(f"{c:15s} {fmt(m)}   {np.median(flags[c]):.2f}, {np.min(flags[c]):.2f}")
    print(f"nearest centroid on its own drawn apexes: {np.mean([read(x) == y for x, y in zip(X, Y)]) * 100:.1f} %")

    if a.still:
        print("\nreal stills (mean of the last 5 crops):")
    for name, crops in a.still:
        f = np.array([ratios(mesh.run(p)[0]) for p in frames(crops)[-5:]]).mean(0)
        print(f"{name:15s} {fmt(f)}  -> {read(f)}")

    if a.video:
        crops, labels = a.video
        runs = [mesh.run(p) for p in frames(crops)]
        F = np.array([ratios(lm) for lm, _ in runs])
        print(f"\n{os.path.basename(crops)}: {len(F)} crops; span, its median ratios, what the drawn centroids read")
        for line in open(labels):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            s, e, lab = line.split()[:3]
            seg = F[int(float(s) * FPS):int(float(e) * FPS)]
            got = collections.Counter(read(f) for f in seg).most_common(3)
            share = ", ".join(f"{k} {100 * v / len(seg):.0f} %" for k, v in got)
            print(f"{s:>5}-{e:<5} {lab:8s} {fmt(np.median(seg, 0))}  {share}")


if __name__ == "__main__":
    main()
