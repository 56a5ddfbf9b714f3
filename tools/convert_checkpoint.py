#!/usr/bin/env python3
"""Convert an official Lightning checkpoint (.ckpt) into avoid-everything's
safetensors: Avoid Everything's MπFormer or the MπNets baseline (told apart by
the tensor names).

    python3 tools/convert_checkpoint.py model.ckpt --out weights.safetensors [--heads 8]

MπNets (`point_cloud_encoder.SA_modules.*`, no prefix): every tensor as
float32 under its own name and no config — the Rust loader reads every width
from the shapes and takes the paper's point counts, centres and radii.

Reads `state_dict` (the `mpiformer.` prefix is kept; the Rust loader accepts
it), converts every tensor to float32 except BatchNorm `num_batches_tracked`
(int64, ignored by the loader), infers the config from the shapes (d_model
from token_type_embedding, layers, FF width, robot point count), and stores it
as JSON metadata with --heads (official checkpoints carry no hyper-
parameters; 8 heads is the paper's). Needs torch and numpy.

The robot points an official model was trained with are robofin's: convert
them once with tools/import_robofin_points.py and use that file as the
robot's point set (`RobotFiles.points`).
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from st_io import write_safetensors  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--out", required=True)
    ap.add_argument("--heads", type=int, default=8)
    args = ap.parse_args()
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        sys.exit(f"{args.checkpoint}: no state_dict found")
    if any(n.startswith("point_cloud_encoder.SA_modules.") for n in state):
        tensors = {n: v.detach().cpu().numpy().astype(np.float32) for n, v in state.items() if torch.is_tensor(v)}
        write_safetensors(args.out, tensors, {"source": f"tools/convert_checkpoint.py {os.path.basename(args.checkpoint)} (MπNets)"})
        print(f"wrote {args.out}: {len(tensors)} MπNets tensors")
        return
    tensors = {}
    for name, value in state.items():
        if not torch.is_tensor(value):
            continue
        if not name.startswith("mpiformer."):
            name = "mpiformer." + name
        arr = value.detach().cpu().numpy()
        tensors[name] = arr.astype(np.int64) if name.endswith("num_batches_tracked") else arr.astype(np.float32)
    need = ["mpiformer.token_type_embedding.weight", "mpiformer.point_cloud_embedder.point_id_embedding", "mpiformer.encoder.layers.0.feed_forward.layer1.weight"]
    missing = [n for n in need if n not in tensors]
    if missing:
        sys.exit(f"{args.checkpoint}: not an MπFormer state dict (missing {', '.join(missing)})")
    d = tensors[need[0]].shape[1]
    ids = tensors[need[1]].shape
    layers = 0
    while f"mpiformer.encoder.layers.{layers}.norm_ff.weight" in tensors:
        layers += 1
    if d % args.heads:
        sys.exit(f"d_model {d} is not divisible by {args.heads} heads")
    config = dict(
        d_model=int(d), n_layers=layers, n_heads=args.heads, ff_width=int(tensors[need[2]].shape[0]),
        robot_points=int(ids[1]), obstacle_points=4096, target_points=128, feature_dim=int(ids[2]),
        pc_bounds=[[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]], sa_radii=[0.05, 0.3, 0.5], sa_ratio=0.25, max_neighbours=64,
    )
    write_safetensors(args.out, tensors, {"config": json.dumps(config), "source": f"tools/convert_checkpoint.py {os.path.basename(args.checkpoint)}"})
    print(f"wrote {args.out}: {len(tensors)} tensors, d_model {d}, {layers} layers, {args.heads} heads")


if __name__ == "__main__":
    main()
