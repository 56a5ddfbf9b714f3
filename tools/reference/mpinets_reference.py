#!/usr/bin/env python3
"""MπNets in plain PyTorch, written from shared/reference/spec-models.md §3
(with the validation box's corrections), and the golden-fixture exporter for
the Rust parity tests.

    python3 tools/reference/mpinets_reference.py --config small --out assets/fixtures/mpinets_small.safetensors
    python3 tools/reference/mpinets_reference.py --config full  --out /tmp/mpinets_full.safetensors
    python3 tools/reference/mpinets_reference.py --config small --train --out assets/fixtures/mpinets_train_small.safetensors

Needs torch and numpy only. The official model needs the CUDA-only
pointnet2_ops; its point operations are written out here as the spec states
them: FPS from index 0 with running distances starting at 1e10, never picking
a point with |p|^2 <= 1e-3; ball query keeping the first `nsample` sources by
index with d^2 < r^2, the unused slots filled with the first; grouped input
[(p_j - c_i) / r, features_j] (xyz first); 1x1 convs with LeakyReLU(0.01)
after each, max over the samples; SA3 over all centres on absolute xyz; the
fc layers with GroupNorm(16); the joint encoder; concatenation; the decoder.
Weights are random with the official state-dict names. The file holds the
weights (`w.<name>`), the inputs (`xyz` [B, N, 4], `q` [B, 7]) and every stage
(`stage.*`), plus the config as JSON metadata. With --train also the
gradients of L = sum(C * dq) (`grad.<name>`) and the weights after one and two
steps of the released optimiser (clip_grad_norm_(1.0), then Adam, betas
0.9/0.999, no weight decay) at lr `train.lr` (`step1.<name>`, `step2.<name>`).
"""

import argparse
import json
import math
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from st_io import write_safetensors  # noqa: E402

CONFIGS = {
    "small": dict(
        robot_points=256, obstacle_points=512, target_points=32, sa_centres=[128, 32],
        sa_channels=[[4, 16, 16, 16], [19, 32, 32, 64], [67, 64, 64, 128]],
        fc=[128, 256, 128, 128], joint_encoder=[7, 32, 64, 128, 128, 64], decoder=[192, 64, 32, 16, 7],
    ),
    "full": dict(
        robot_points=2048, obstacle_points=4096, target_points=128, sa_centres=[512, 128],
        sa_channels=[[4, 64, 64, 64], [67, 128, 128, 256], [259, 512, 512, 1024]],
        fc=[1024, 4096, 2048, 2048], joint_encoder=[7, 32, 64, 128, 128, 64], decoder=[2112, 512, 256, 128, 7],
    ),
}
COMMON = dict(sa_radii=[0.05, 0.3], max_neighbours=128, groups=16)
SLOPE = 0.01
# Large enough for the optimiser's updates to show in f32.
TRAIN_LR = 1e-2


def random_weights(c, g):
    """Official names (spec-models §3.3): PyTorch's default U(±1/√fan_in) for convs and
    Linears; GroupNorm affine near identity."""
    w = {}

    def uni(shape, fan_in):
        b = 1.0 / math.sqrt(fan_in)
        return (torch.rand(*shape, generator=g) * 2 - 1) * b

    for i, ch in enumerate(c["sa_channels"]):
        for l, name in enumerate(["0", "2", "4"]):
            p = f"point_cloud_encoder.SA_modules.{i}.mlps.0.{name}"
            w[p + ".weight"] = uni((ch[l + 1], ch[l], 1, 1), ch[l])
            w[p + ".bias"] = uni((ch[l + 1],), ch[l])
    fc = c["fc"]
    for l, name in enumerate(["0", "3", "6"]):
        w[f"point_cloud_encoder.fc_layer.{name}.weight"] = uni((fc[l + 1], fc[l]), fc[l])
        w[f"point_cloud_encoder.fc_layer.{name}.bias"] = uni((fc[l + 1],), fc[l])
    for l, name in enumerate(["1", "4"]):
        w[f"point_cloud_encoder.fc_layer.{name}.weight"] = 0.7 + 0.6 * torch.rand(fc[l + 1], generator=g)
        w[f"point_cloud_encoder.fc_layer.{name}.bias"] = 0.2 * torch.rand(fc[l + 1], generator=g) - 0.1
    for key, widths in [("feature_encoder", c["joint_encoder"]), ("decoder", c["decoder"])]:
        for l in range(len(widths) - 1):
            w[f"{key}.{2 * l}.weight"] = uni((widths[l + 1], widths[l]), widths[l])
            w[f"{key}.{2 * l}.bias"] = uni((widths[l + 1],), widths[l])
    return w


def fps(pos, k):
    """pointnet2_ops: start at 0, distances from 1e10, never pick |p|^2 <= 1e-3."""
    n = pos.shape[0]
    dist = torch.full((n,), 1e10)
    skip = (pos * pos).sum(1) <= 1e-3
    idx = [0]
    for _ in range(1, k):
        d = ((pos - pos[idx[-1]]) ** 2).sum(1)
        dist = torch.where(skip, dist, torch.minimum(dist, d))
        cand = torch.where(skip, torch.full_like(dist, -1.0), dist)
        idx.append(int(torch.argmax(cand)))  # first maximum: the lowest index on ties
    return torch.tensor(idx, dtype=torch.int64)


def ball_query(pos, centres, r, nsample):
    """The first `nsample` sources by index with d^2 < r^2; unused slots repeat the first."""
    out = torch.empty(centres.shape[0], nsample, dtype=torch.int64)
    counts = torch.empty(centres.shape[0], dtype=torch.int64)
    for i, c in enumerate(centres):
        hits = torch.nonzero(((pos - c) ** 2).sum(1) < r * r).flatten()[:nsample]
        out[i] = hits[0]
        out[i, : len(hits)] = hits
        counts[i] = len(hits)
    return out, counts


def shared_mlp(w, i, h):
    """Three 1x1 convs, LeakyReLU(0.01) after each (h: [..., C_in])."""
    for name in ["0", "2", "4"]:
        p = f"point_cloud_encoder.SA_modules.{i}.mlps.0.{name}"
        h = F.leaky_relu(h @ w[p + ".weight"][:, :, 0, 0].T + w[p + ".bias"], SLOPE)
    return h


def set_abstraction(w, i, c, pos, x):
    k, r = c["sa_centres"][i], c["sa_radii"][i]
    idx = fps(pos, k)
    centres = pos[idx]
    nbr, counts = ball_query(pos, centres, r, c["max_neighbours"])
    grouped = torch.cat([(pos[nbr] - centres[:, None, :]) / r, x[nbr]], dim=-1)
    feats = shared_mlp(w, i, grouped).max(dim=1).values
    return idx, nbr, counts, centres, feats


def linear(w, name, h):
    return h @ w[name + ".weight"].T + w[name + ".bias"]


def forward(w, c, xyz, q):
    """One example: xyz [N, 4] (x, y, z, label), q [7] normalised."""
    pos, x = xyz[:, :3], xyz[:, 3:4]
    s = {}
    for i in range(2):
        idx, nbr, counts, pos, x = set_abstraction(w, i, c, pos, x)
        s[f"sa{i + 1}.idx"], s[f"sa{i + 1}.nbr"], s[f"sa{i + 1}.count"] = idx, nbr, counts
        s[f"sa{i + 1}.pos"], s[f"sa{i + 1}.features"] = pos, x
    g = shared_mlp(w, 2, torch.cat([pos, x], dim=-1)).max(dim=0).values
    s["sa3.features"] = g
    p = "point_cloud_encoder.fc_layer"
    h = linear(w, f"{p}.0", g)
    h = F.leaky_relu(F.group_norm(h[None], c["groups"], w[f"{p}.1.weight"], w[f"{p}.1.bias"])[0], SLOPE)
    h = linear(w, f"{p}.3", h)
    h = F.leaky_relu(F.group_norm(h[None], c["groups"], w[f"{p}.4.weight"], w[f"{p}.4.bias"])[0], SLOPE)
    s["pc_code"] = linear(w, f"{p}.6", h)
    j = q
    n_enc = len(c["joint_encoder"]) - 1
    for l in range(n_enc):
        j = linear(w, f"feature_encoder.{2 * l}", j)
        if l + 1 < n_enc:
            j = F.leaky_relu(j, SLOPE)
    s["joint_code"] = j
    d = torch.cat([s["pc_code"], j])
    n_dec = len(c["decoder"]) - 1
    for l in range(n_dec):
        d = linear(w, f"decoder.{2 * l}", d)
        if l + 1 < n_dec:
            d = F.leaky_relu(d, SLOPE)
    s["delta_q"] = d
    return s


def random_inputs(c, batch, g):
    """Clouds shaped like the real ones, a few robot points at the origin (never FPS centres)."""
    r, o, t = c["robot_points"], c["obstacle_points"], c["target_points"]
    robot = torch.rand(batch, r, 3, generator=g) * torch.tensor([0.4, 0.3, 0.9]) + torch.tensor([-0.1, -0.15, 0.0])
    robot[:, 5::50] = torch.tensor([0.01, -0.01, 0.02])
    obst = torch.rand(batch, o, 3, generator=g) * torch.tensor([0.8, 1.4, 0.7]) + torch.tensor([0.3, -0.7, 0.0])
    target = torch.rand(batch, t, 3, generator=g) * 0.12 + torch.tensor([0.5, 0.1, 0.4])
    labels = torch.cat([torch.zeros(batch, r, 1), torch.ones(batch, o, 1), 2 * torch.ones(batch, t, 1)], dim=1)
    xyz = torch.cat([torch.cat([robot, obst, target], dim=1), labels], dim=2)
    q = torch.rand(batch, 7, generator=g) * 2 - 1
    return xyz, q


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", choices=sorted(CONFIGS), default="small")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--train", action="store_true", help="also export gradients and two optimiser steps")
    args = ap.parse_args()
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    c = dict(CONFIGS[args.config], **COMMON)
    g = torch.Generator().manual_seed(args.seed)
    w = random_weights(c, g)
    xyz, q = random_inputs(c, args.batch, g)
    with torch.no_grad():
        stages = [forward(w, c, xyz[b], q[b]) for b in range(args.batch)]
    t = {f"w.{k}": v.float().numpy() for k, v in w.items()}
    t.update(xyz=xyz.numpy(), q=q.numpy())
    for name in stages[0]:
        stacked = torch.stack([s[name] for s in stages])
        t[f"stage.{name}"] = stacked.numpy().astype(np.int64 if stacked.dtype == torch.int64 else np.float32)
    if args.train:
        params = {k: v.clone().requires_grad_(True) for k, v in w.items()}

        def batch_delta():
            return torch.stack([forward(params, c, xyz[b], q[b])["delta_q"] for b in range(args.batch)])

        C = torch.rand(args.batch, 7, generator=g) * 2 - 1
        (batch_delta() * C).sum().backward()
        t["train.C"] = C.numpy()
        for k, v in params.items():
            t[f"grad.{k}"] = v.grad.numpy().copy()
        trainable = list(params.values())
        opt = torch.optim.Adam(trainable, lr=TRAIN_LR, betas=(0.9, 0.999), eps=1e-8)
        for step in range(2):
            if step > 0:
                opt.zero_grad()
                (batch_delta() * C).sum().backward()
            torch.nn.utils.clip_grad_norm_(trainable, 1.0)
            opt.step()
            for k, v in params.items():
                t[f"step{step + 1}.{k}"] = v.detach().numpy().copy()
        t["train.lr"] = np.array([TRAIN_LR], dtype=np.float32)
    meta = {"config": json.dumps(c), "source": f"tools/reference/mpinets_reference.py --config {args.config} --seed {args.seed}{' --train' if args.train else ''}, torch {torch.__version__}"}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_safetensors(args.out, t, meta)
    print(f"wrote {args.out}: {len(t)} tensors; delta_q[0] = {stages[0]['delta_q'].tolist()}")


if __name__ == "__main__":
    main()
