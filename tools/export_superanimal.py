#!/usr/bin/env python3
"""Export SuperAnimal-Quadruped (DeepLabCut model zoo) to the TorchScript file Articulate3D loads.

LICENCE: the SuperAnimal weights are for research / non-commercial use only (DeepLabCut README;
model card on Hugging Face: commercial licences via EPFL-TTO). Articulate3D does not ship them or
any file derived from them. You, the deployer, download the weights yourself and run this script.

Usage (torch 1.13 + a matching timm, CPU is fine; the service links libtorch 1.13):

  python3 tools/export_superanimal.py \
      --snapshot superanimal_quadruped_hrnet_w32.pt --out MODEL_DIR/superanimal_quadruped.pt \
      [--reference-input crops.pt --reference-heatmaps heatmaps.pt]

--snapshot is the model-zoo file (a pickled dict whose "model" entry is the state dict), downloaded
from the Hugging Face repository mwmathis/DeepLabCutModelZoo-SuperAnimal-Quadruped. Only
architecture hrnet_w32 (default) and resnet_50 are supported.

The exported module takes one float tensor [N, 3, 256, 256] (RGB, /255, ImageNet mean/std — the
C++ side normalises) and returns the heatmaps [N, 39, 64, 64] (hrnet_w32) or the tuple
(heatmaps [N, 39, 33, 33], locref [N, 78, 33, 33]) (resnet_50). Decoding stays in C++.
Beside it a manifest <out>.json records the source file name and SHA-256, input size,
normalisation, stride, locref_std and the keypoint names.

If a reference pair made with DeepLabCut itself (environment with DLC 3 + torch 2: the crops it fed
the model and the heatmaps it got) is given, the export is checked against it: max |difference|
below 1e-4 and identical argmax cells, else the script fails.
"""
import argparse
import hashlib
import json
import os
import sys

import torch
import torch.nn as nn

from superanimal_contract import INPUT_SIZE, KEYPOINTS, LOCREF_STD, MEAN, STD

BACKBONE_PREFIX = "backbone.model."
HEATMAP_PREFIX = "heads.bodypart.heatmap_head.deconv_layers.0."
LOCREF_PREFIX = "heads.bodypart.locref_head.deconv_layers.0."


class HrnetPose(nn.Module):
    """timm hrnet_w32 (features_only, out_indices 1..4, plain feature location), highest-resolution
    branch (stride 4, 32 channels), then the 1x1 transposed convolution 32 -> 39."""

    def __init__(self, timm):
        super().__init__()
        self.backbone = timm.create_model("hrnet_w32", pretrained=False, features_only=True,
                                          feature_location="", out_indices=(1, 2, 3, 4))
        self.heatmap = nn.ConvTranspose2d(32, len(KEYPOINTS), kernel_size=1)

    def forward(self, x):
        return self.heatmap(self.backbone(x)[0])


class ResnetPose(nn.Module):
    """timm resnet50_gn at output stride 16, two 3x3 stride-2 transposed convolutions (no padding:
    16 -> 33 cells) for the heatmaps and the interleaved (dx, dy) location refinement."""

    def __init__(self, timm):
        super().__init__()
        self.backbone = timm.create_model("resnet50_gn", pretrained=False, features_only=True,
                                          output_stride=16, out_indices=(4,))
        self.heatmap = nn.ConvTranspose2d(2048, len(KEYPOINTS), kernel_size=3, stride=2)
        self.locref = nn.ConvTranspose2d(2048, 2 * len(KEYPOINTS), kernel_size=3, stride=2)

    def forward(self, x):
        f = self.backbone(x)[-1]
        return self.heatmap(f), self.locref(f)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def split_state_dict(state, arch):
    """Maps DLC's key names onto the wrapper's modules; nothing may be left over."""
    backbone, heads = {}, {}
    for key, value in state.items():
        if key.startswith(BACKBONE_PREFIX):
            backbone[key[len(BACKBONE_PREFIX):]] = value
        elif key.startswith(HEATMAP_PREFIX):
            heads["heatmap." + key[len(HEATMAP_PREFIX):]] = value
        elif arch == "resnet_50" and key.startswith(LOCREF_PREFIX):
            heads["locref." + key[len(LOCREF_PREFIX):]] = value
        else:
            raise SystemExit(f"unexpected key in the snapshot: {key}")
    return backbone, heads


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--snapshot", required=True, help="superanimal_quadruped_<arch>.pt from the model zoo")
    p.add_argument("--out", required=True, help="output TorchScript file (e.g. MODEL_DIR/superanimal_quadruped.pt)")
    p.add_argument("--arch", choices=["hrnet_w32", "resnet_50"], default="hrnet_w32")
    p.add_argument("--reference-input", help="tensor file [N,3,256,256] of normalised crops DLC ran")
    p.add_argument("--reference-heatmaps", help="tensor file of DLC's heatmaps for those crops")
    args = p.parse_args()

    try:
        import timm
    except ImportError:
        raise SystemExit("timm is required (the version matching torch 1.13)")

    snapshot = torch.load(args.snapshot, map_location="cpu")
    state = snapshot.get("model", snapshot) if isinstance(snapshot, dict) else None
    if not isinstance(state, dict):
        raise SystemExit("the snapshot is not a dict with a 'model' state dict")

    model = HrnetPose(timm) if args.arch == "hrnet_w32" else ResnetPose(timm)
    backbone, heads = split_state_dict(state, args.arch)
    try:  # strict: fix key prefixes only, never shapes (docs/keypoints.md, "SuperAnimal keypoints")
        model.load_state_dict({**{"backbone." + k: v for k, v in backbone.items()}, **heads}, strict=True)
    except RuntimeError as e:
        raise SystemExit(f"the snapshot does not fit the {args.arch} architecture: {e}")
    model.eval()

    example = torch.zeros(1, 3, INPUT_SIZE, INPUT_SIZE)
    with torch.no_grad():
        traced = torch.jit.freeze(torch.jit.trace(model, example))
        # Tracing is exact for HRNet/ResNet (no data-dependent control flow); check batching anyway.
        batch = torch.randn(4, 3, INPUT_SIZE, INPUT_SIZE)
        together = traced(batch)
        together = together if isinstance(together, tuple) else (together,)
        for i in range(4):
            single = traced(batch[i:i + 1])
            single = single if isinstance(single, tuple) else (single,)
            for a, b in zip(together, single):
                if (a[i:i + 1] - b).abs().max().item() > 1e-4:
                    raise SystemExit("batched and single outputs differ: the trace is not usable")
        if args.reference_input:
            x = torch.load(args.reference_input)
            ref = torch.load(args.reference_heatmaps)
            out = traced(x)
            heat = out[0] if isinstance(out, tuple) else out
            diff = (heat - ref).abs().max().item()
            same_argmax = torch.equal(heat.flatten(2).argmax(2), ref.flatten(2).argmax(2))
            print(f"reference check: max |heatmap difference| {diff:.3g}, identical argmax: {same_argmax}")
            if diff > 1e-4 or not same_argmax:
                raise SystemExit("the export does not reproduce DeepLabCut's heatmaps")

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    traced.save(args.out)
    manifest = {
        "format": "articulate3d-superanimal-torchscript",
        "architecture": args.arch,
        "input_size": INPUT_SIZE,
        "stride": 4 if args.arch == "hrnet_w32" else 8,
        "locref_std": LOCREF_STD,
        "mean": MEAN,
        "std": STD,
        "keypoints": KEYPOINTS,
        "source_file": os.path.basename(args.snapshot),
        "source_sha256": sha256(args.snapshot),
        "licence": "SuperAnimal weights: research / non-commercial use only (DeepLabCut; EPFL-TTO for commercial use)",
    }
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump(manifest, f, indent=1)
    print(f"wrote {args.out} and its manifest", file=sys.stderr)


if __name__ == "__main__":
    main()
