#!/usr/bin/env python3
"""Export a facepilot model folder to ONNX with the PyTorch reference network, as the anchor that
`facepilot bench model` times ONNX Runtime on, beside our engine, for the shipped model's shape.

  pip install torch timm onnx onnxscript        # once (heavy; only for making the files)
  python3 scripts/export_onnx.py [--model models/default] [--out crates/facepilot/anchors]

It builds `../shared/reference/gba.py`'s GBA on timm's GhostNet at the folder's width
(`ghostnet_050` for width 0.5), loads the folder's `model.safetensors` (the reference's own
tensor names) strictly, checks that the exported files give PyTorch's outputs under ONNX
Runtime, and writes, for the folder's image size S:
  frame_backbone_S.onnx   one frame 1x3xSxS -> GhostNet feature map
  clip_S_T8.onnx          one clip 1x8x3xSxS -> logits
"""
import argparse, json, os, sys

import numpy as np
import torch
import torch.nn as nn

WIDTHS = {0.5: "ghostnet_050", 1.0: "ghostnet_100", 1.3: "ghostnet_130"}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="models/default")
    ap.add_argument("--out", default="crates/facepilot/anchors")
    ap.add_argument("--reference", default="../shared/reference")
    ap.add_argument("--frames", type=int, default=8)
    a = ap.parse_args()
    sys.path.insert(0, os.path.abspath(a.reference))
    import gba
    import timm
    from safetensors.torch import load_file

    cfg = json.load(open(os.path.join(a.model, "config.json")))
    arch = WIDTHS.get(float(cfg["width"]))
    if arch is None:
        sys.exit(f"width {cfg['width']}: timm has no GhostNet of that width ({sorted(WIDTHS)})")
    state = load_file(os.path.join(a.model, "model.safetensors"))
    feat_dim = state["spatial_attn.weight"].shape[1]

    def make_backbone():  # the reference's make_backbone, at the folder's width
        bb = timm.create_model(arch, pretrained=False)
        for name in ["global_pool", "conv_head", "act2", "flatten", "classifier"]:
            setattr(bb, name, nn.Identity())
        return bb

    gba.make_backbone = make_backbone
    net = gba.GBA(num_classes=len(cfg["class_names"]), feat_dim=feat_dim, proj_dim=cfg["proj_dim"],
                  hidden=cfg["hidden"], attn_dim=cfg["attn_dim"])
    net.load_state_dict(state, strict=True)
    net.eval()
    s, t = cfg["image_size"], a.frames
    os.makedirs(a.out, exist_ok=True)
    cases = [(f"frame_backbone_{s}", gba.Backbone(net.backbone), (1, 3, s, s)),
             (f"clip_{s}_T{t}", net, (1, t, 3, s, s))]
    import onnxruntime as ort
    for name, module, shape in cases:
        x = torch.randn(*shape, generator=torch.Generator().manual_seed(0))
        path = os.path.join(a.out, name + ".onnx")
        with torch.no_grad():
            want = module(x).numpy()
            # torch's dynamo exporter (its TorchScript one gets the bidirectional LSTM wrong
            # here: logits off by 3), BatchNorm folded by its optimiser, then one file.
            torch.onnx.export(module, (x,), path, input_names=["x"], output_names=["y"], opset_version=18,
                              dynamo=True, verbose=False)
        import onnx
        onnx.save(onnx.load(path), path, save_as_external_data=False)
        if os.path.exists(path + ".data"):
            os.remove(path + ".data")
        got = ort.InferenceSession(path, providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})[0]
        err = float(np.abs(got - want).max())
        if err > 1e-3:
            sys.exit(f"{path}: ONNX Runtime differs from PyTorch by {err}")
        print(f"{path}: {shape} -> {tuple(want.shape)}, max |ORT - torch| = {err:.2e}, "
              f"{os.path.getsize(path) / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
