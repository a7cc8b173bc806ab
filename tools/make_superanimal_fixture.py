#!/usr/bin/env python3
"""Writes small TorchScript test fixtures with the exact input/output contracts of the networks the
keypoint stage loads, on seeded random weights (never real weights):

  superanimal_quadruped.pt (+ .json)   SuperAnimal-Quadruped HRNet-W32 contract:
                                       [N, 3, 256, 256] normalised RGB -> heatmaps [N, 39, 64, 64]
  superanimal_resnet50.pt (+ .json)    ResNet-50 contract: -> (heatmaps [N, 39, 33, 33],
                                                               locref [N, 78, 33, 33])
  dinov2_vitb14.pt                     DINOv2 ViT-B/14 block-11 tokens contract:
                                       [N, 3, 840, 840] -> [N, 3600, 768]
  reference_crop.rgb                   one 256x256 RGB8 crop (raw bytes, row-major)
  reference_heatmaps.f32               the HRNet fixture's heatmaps for that crop, computed here
                                       with the ImageNet normalisation ([39, 64, 64] float32 LE)
  reference.json                       argmax cell and score per keypoint of those heatmaps

The C++ tests load the modules with torch::jit::load and check their decoding against these
references. Run with Debian's python3-torch (1.13), the libtorch version the service links.
"""
import argparse
import json
import os

import torch
import torch.nn as nn

from superanimal_contract import INPUT_SIZE, KEYPOINTS, LOCREF_STD, MEAN, STD



class TinyHrnetContract(nn.Module):
    """Stride-4 backbone stand-in plus DLC's head: a 1x1 transposed convolution to 39 channels."""

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, 8, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(8, 16, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(16, 16, 3, padding=1), nn.ReLU())
        self.head = nn.ConvTranspose2d(16, 39, 1)

    def forward(self, x):
        return self.head(self.stem(x))


class TinyResnetContract(nn.Module):
    """Stride-16 backbone stand-in plus two 3x3 stride-2 transposed-conv heads (16 -> 33 cells)."""

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, 16, 16, stride=16), nn.ReLU())
        self.heatmap = nn.ConvTranspose2d(16, 39, 3, stride=2)
        self.locref = nn.ConvTranspose2d(16, 78, 3, stride=2)

    def forward(self, x):
        f = self.stem(x)
        return self.heatmap(f), self.locref(f)


class TinyDinoContract(nn.Module):
    """Patch embedding at stride 14 and one mixing layer: [N,3,840,840] -> [N, 3600, 768]."""

    def __init__(self):
        super().__init__()
        self.patch = nn.Conv2d(3, 768, 14, stride=14)
        self.mix = nn.Linear(768, 768)

    def forward(self, x):
        t = self.patch(x).flatten(2).transpose(1, 2)
        return t + self.mix(torch.tanh(t))


def save_traced(module, example, path):
    module.eval()
    with torch.no_grad():
        traced = torch.jit.trace(module, example)
        traced = torch.jit.freeze(traced)
    traced.save(path)


def manifest(arch, stride):
    return {"format": "articulate3d-superanimal-torchscript", "architecture": arch,
            "input_size": INPUT_SIZE, "stride": stride, "locref_std": LOCREF_STD, "mean": MEAN, "std": STD,
            "keypoints": KEYPOINTS, "source_file": "seeded random test fixture",
            "source_sha256": ""}


def reference_crop():
    """A deterministic, structured RGB crop (gradients and a few discs)."""
    y, x = torch.meshgrid(torch.arange(256.0), torch.arange(256.0), indexing="ij")
    r = (x * 0.9 + 20) % 256
    g = (y * 0.8 + 40 * torch.sin(x / 17.0)) % 256
    b = 128 + 100 * torch.sin((x + y) / 23.0)
    for cx, cy, rad in ((80, 90, 30), (170, 150, 40), (60, 200, 20)):
        inside = (x - cx) ** 2 + (y - cy) ** 2 < rad ** 2
        r[inside], g[inside], b[inside] = 250, 30, 200
    return torch.stack([r, g, b], dim=-1).clamp(0, 255).to(torch.uint8)  # H, W, 3


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    torch.manual_seed(args.seed)

    hrnet = TinyHrnetContract()
    save_traced(hrnet, torch.zeros(1, 3, 256, 256), os.path.join(args.out, "superanimal_quadruped.pt"))
    with open(os.path.join(args.out, "superanimal_quadruped.json"), "w") as f:
        json.dump(manifest("hrnet_w32", 4), f, indent=1)

    resnet = TinyResnetContract()
    save_traced(resnet, torch.zeros(1, 3, 256, 256), os.path.join(args.out, "superanimal_resnet50.pt"))
    with open(os.path.join(args.out, "superanimal_resnet50.json"), "w") as f:
        json.dump(manifest("resnet_50", 8), f, indent=1)

    save_traced(TinyDinoContract(), torch.zeros(1, 3, 840, 840), os.path.join(args.out, "dinov2_vitb14.pt"))

    crop = reference_crop()
    with open(os.path.join(args.out, "reference_crop.rgb"), "wb") as f:
        f.write(crop.numpy().tobytes())
    x = crop.permute(2, 0, 1).float().div(255.0)
    x = (x - torch.tensor(MEAN).view(3, 1, 1)) / torch.tensor(STD).view(3, 1, 1)
    with torch.no_grad():
        heat = hrnet(x.unsqueeze(0))[0].contiguous()
    with open(os.path.join(args.out, "reference_heatmaps.f32"), "wb") as f:
        f.write(heat.numpy().astype("<f4").tobytes())
    flat = heat.flatten(1)
    idx = flat.argmax(dim=1)
    ref = {"shape": list(heat.shape), "argmax_x": (idx % heat.shape[2]).tolist(),
           "argmax_y": (idx // heat.shape[2]).tolist(),
           "score": flat.max(dim=1).values.clamp(0, 1).tolist()}
    with open(os.path.join(args.out, "reference.json"), "w") as f:
        json.dump(ref, f)


if __name__ == "__main__":
    main()
