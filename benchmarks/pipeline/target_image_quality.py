#!/usr/bin/env python3
"""Target-image mode over the shared assets and their clips (issue 9's measurable quality).

For every asset and clip, the job's targets are the renderer's images of one clip frame, matched to
the rest-pose renders by the classical matcher (not projected ground truth) and solved; the tool
reports the joint and vertex error against the true clip pose. Prints one markdown table.

    benchmarks/pipeline/target_image_quality.py TOOL SHARED_DIR OUT_DIR [--views 8] [--fraction 0.6]
"""
import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

ASSETS = ["khronos/Fox.glb", "khronos/CesiumMan.glb", "khronos/RiggedFigure.glb", "quaternius/Horse.glb",
          "quaternius/Deer.glb", "quaternius/ShibaInu.glb", "quaternius/Fox.glb", "quaternius/Alpaca.glb",
          "quaternius/Sheep.glb", "quaternius/Chicken.glb", "quaternius/Frog.glb", "sketchfab/phoenix_bird.glb"]
CLIP_LINE = re.compile(r"^\s+(.+) ([0-9.]+) s \(([0-9.]+)\.\.([0-9.]+)\), \d+ channels$")


def clips(tool, path):
    out = subprocess.run([tool, "inspect", str(path)], check=True, capture_output=True, text=True).stdout
    found, in_clips = [], False
    for line in out.splitlines():
        if line.startswith("clips"):
            in_clips = True
            continue
        if in_clips:
            m = CLIP_LINE.match(line)
            if not m:
                break
            found.append((m.group(1), float(m.group(3)), float(m.group(4))))
    return found


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("tool")
    ap.add_argument("shared")
    ap.add_argument("out")
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--fraction", type=float, default=0.6)
    ap.add_argument("--clips-per-asset", type=int, default=2)
    a = ap.parse_args()
    print("| asset | clip@t | correspondences | MPJPE % rest → solved | vertex % rest → solved | reprojection px | wall s |")
    print("|---|---|---|---|---|---|---|")
    for rel in ASSETS:
        path = Path(a.shared) / "assets" / rel
        for name, start, end in clips(a.tool, path)[: a.clips_per_asset]:
            t = round(start + a.fraction * (end - start), 3)
            out = Path(a.out) / f"{rel.replace('/', '_')}_{re.sub(r'[^A-Za-z0-9]+', '_', name)}"
            t0 = time.time()
            run = subprocess.run([a.tool, "articulate", "--mesh", str(path), "--views", str(a.views),
                                  "--target-clip", f"{name}@{t}", "--out", str(out)], capture_output=True, text=True)
            wall = time.time() - t0
            if run.returncode != 0:
                reason = (run.stderr.strip().splitlines() or ["?"])[-1]
                print(f"| {rel} | {name}@{t} | failed: {reason} | | | | {wall:.1f} |")
                continue
            s = json.loads((out / "summary.json").read_text())
            g = s["ground_truth"]
            count = s["correspondences"]
            rep = s["reprojection_px"]
            rep_text = f"{rep['before_mean']:.2f} → {rep['after_mean']:.2f}"
            print(f"| {rel} | {name}@{t} | {count} | {g['rest_mpjpe_percent']:.2f} → {g['mpjpe_percent']:.2f} | "
                  f"{g['rest_vertex_percent']:.2f} → {g['vertex_percent']:.2f} | {rep_text} | {wall:.1f} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
