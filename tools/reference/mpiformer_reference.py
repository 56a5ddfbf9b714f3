#!/usr/bin/env python3
"""MπFormer in plain PyTorch, written from shared/reference/spec-models.md §1.2,
and the golden-fixture exporter for the Rust parity tests.

    python3 tools/reference/mpiformer_reference.py --config small --out assets/fixtures/mpiformer_small.safetensors
    python3 tools/reference/mpiformer_reference.py --config full  --out /tmp/mpiformer_full.safetensors
    python3 tools/reference/mpiformer_reference.py --config tiny --train --out assets/fixtures/mpiformer_train_tiny.safetensors

Needs torch and numpy only. torch_geometric's fps/radius need compiled
extensions, so FPS and ball query are written out here exactly as the spec
states them (FPS from index 0; the first 64 sources by index with squared
distance strictly below r²); MLP, BatchNorm (eval), PointNetConv's message
[x_j, pos_j − pos_i] with max aggregation, the 3-D positional encoding and the
pre-norm encoder follow the spec's formulas. Weights are random with the
official state-dict names. The file holds the weights (`w.<name>`), the inputs
(`point_cloud`, `point_cloud_labels`, `q`, `bounds`) and every stage
(`stage.*`), plus the config as JSON metadata.
"""

import argparse
import json
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from st_io import write_safetensors  # noqa: E402

CONFIGS = {
    "tiny": dict(d_model=32, n_layers=2, n_heads=4, ff_width=64, robot_points=64, obstacle_points=128, target_points=16),
    "small": dict(d_model=64, n_layers=2, n_heads=8, ff_width=256, robot_points=256, obstacle_points=512, target_points=32),
    "full": dict(d_model=512, n_layers=8, n_heads=8, ff_width=2048, robot_points=2048, obstacle_points=4096, target_points=128),
}
COMMON = dict(feature_dim=4, pc_bounds=[[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]], sa_radii=[0.05, 0.3, 0.5], sa_ratio=0.25, max_neighbours=64)


def sa_channels(c):
    return [[c["feature_dim"] + 3, 64, 64, 64], [67, 128, 128, 256], [259, 256, 512, c["d_model"]]]


TRAIN_LR = 1e-2


def random_weights(c, g):
    """Official names (spec-models §1.4); Linear U(±1/√in), embeddings N(0,1), norms near identity."""
    d, w = c["d_model"], {}

    def lin(name, out, inp):
        b = 1.0 / math.sqrt(inp)
        w[name + ".weight"] = (torch.rand(out, inp, generator=g) * 2 - 1) * b
        w[name + ".bias"] = (torch.rand(out, generator=g) * 2 - 1) * b

    w["action_tokens"] = torch.randn(1, 1, d, generator=g)
    w["point_cloud_embedder.point_id_embedding"] = torch.randn(1, c["robot_points"], c["feature_dim"], generator=g)
    for i, ch in enumerate(sa_channels(c)):
        p = f"point_cloud_embedder.sa{i + 1}_module.conv.local_nn"
        for l in range(3):
            lin(f"{p}.lins.{l}", ch[l + 1], ch[l])
        for n in range(2):
            m = f"{p}.norms.{n}.module"
            w[m + ".weight"] = 0.7 + 0.6 * torch.rand(ch[n + 1], generator=g)
            w[m + ".bias"] = 0.2 * torch.rand(ch[n + 1], generator=g) - 0.1
            w[m + ".running_mean"] = 0.2 * torch.rand(ch[n + 1], generator=g) - 0.1
            w[m + ".running_var"] = 0.5 + 1.5 * torch.rand(ch[n + 1], generator=g)
    w["point_cloud_embedder.feature_encoder.weight"] = torch.randn(3, c["feature_dim"], generator=g)
    lin("feature_embedder", d, 7)
    lin("action_decoder", 7, d)
    for l in range(c["n_layers"]):
        p = f"encoder.layers.{l}"
        for q in ("query", "key", "value"):
            lin(f"{p}.self_attn.{q}.linear", d, d)
        lin(f"{p}.self_attn.output", d, d)
        lin(f"{p}.feed_forward.layer1", c["ff_width"], d)
        lin(f"{p}.feed_forward.layer2", d, c["ff_width"])
        for n in ("norm_self_attn", "norm_ff"):
            w[f"{p}.{n}.weight"] = 0.7 + 0.6 * torch.rand(d, generator=g)
            w[f"{p}.{n}.bias"] = 0.2 * torch.rand(d, generator=g) - 0.1
    w["encoder.norm.weight"] = 0.7 + 0.6 * torch.rand(d, generator=g)
    w["encoder.norm.bias"] = 0.2 * torch.rand(d, generator=g) - 0.1
    w["token_type_embedding.weight"] = torch.randn(3, d, generator=g)
    return w


def fps(pos, k):
    """pos [n, 3] → k indices, selection order, start 0; running min initialised to 5e4."""
    n = pos.shape[0]
    dist = torch.full((n,), 5e4)
    idx = [0]
    for _ in range(k - 1):
        d = ((pos - pos[idx[-1]]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        idx.append(int(torch.argmax(dist)))  # first maximum = lowest index on ties
    return torch.tensor(idx)


def ball_query(pos, centres, r, max_n):
    """First max_n sources by index with ‖p − c‖² < r², for each centre index."""
    nbr, count = torch.full((len(centres), max_n), -1, dtype=torch.int64), torch.zeros(len(centres), dtype=torch.int64)
    for i, ci in enumerate(centres.tolist()):
        inside = torch.nonzero(((pos - pos[ci]) ** 2).sum(-1) < r * r).flatten()[:max_n]
        nbr[i, : len(inside)] = inside
        count[i] = len(inside)
    return nbr, count


def mlp(w, p, h):
    for l in range(3):
        h = h @ w[f"{p}.lins.{l}.weight"].T + w[f"{p}.lins.{l}.bias"]
        if l < 2:
            m = f"{p}.norms.{l}.module"
            h = (h - w[m + ".running_mean"]) / torch.sqrt(w[m + ".running_var"] + 1e-5) * w[m + ".weight"] + w[m + ".bias"]
            h = torch.relu(h)
    return h


def set_abstraction(w, i, c, pos, x):
    """One example: returns centre indices, neighbours, counts, features, centre positions."""
    k = math.ceil(c["sa_ratio"] * pos.shape[0])
    idx = fps(pos, k)
    nbr, count = ball_query(pos, idx, c["sa_radii"][i], c["max_neighbours"])
    p = f"point_cloud_embedder.sa{i + 1}_module.conv.local_nn"
    out = torch.empty(k, sa_channels(c)[i][3])
    for ci in range(k):
        j = nbr[ci, : count[ci]]
        msg = mlp(w, p, torch.cat([x[j], pos[j] - pos[idx[ci]]], dim=1))
        out[ci] = msg.max(dim=0).values
    return idx, nbr, count, out, pos[idx]


def mlp_train(w, p, h):
    """The MLP in training mode: BatchNorm with the batch's statistics (biased variance)."""
    for l in range(3):
        h = h @ w[f"{p}.lins.{l}.weight"].T + w[f"{p}.lins.{l}.bias"]
        if l < 2:
            m = f"{p}.norms.{l}.module"
            mean, var = h.mean(0), h.var(0, unbiased=False)
            h = torch.relu((h - mean) / torch.sqrt(var + 1e-5) * w[m + ".weight"] + w[m + ".bias"])
    return h


def set_abstraction_train(w, i, c, pos, x):
    """A batch ([B, n, 3], [B, n, F]): every edge of every example through one
    training-mode MLP (BatchNorm over all of them, as PyG), max per centre."""
    k = math.ceil(c["sa_ratio"] * pos.shape[1])
    p = f"point_cloud_embedder.sa{i + 1}_module.conv.local_nn"
    msgs, owners, centres = [], [], []
    for b in range(pos.shape[0]):
        idx = fps(pos[b], k)
        nbr, count = ball_query(pos[b], idx, c["sa_radii"][i], c["max_neighbours"])
        centres.append(pos[b][idx])
        for ci in range(k):
            j = nbr[ci, : count[ci]]
            msgs.append(torch.cat([x[b][j], pos[b][j] - pos[b][idx[ci]]], dim=1))
            owners += [b * k + ci] * len(j)
    h = mlp_train(w, p, torch.cat(msgs))
    owners = torch.tensor(owners)
    out = torch.stack([h[owners == r].max(dim=0).values for r in range(pos.shape[0] * k)])
    return out.reshape(pos.shape[0], k, -1), torch.stack(centres)


def forward_train(w, c, cloud, labels, q, bounds):
    """The batch through MπFormer in training mode (dropout off): Δq̃ [B, 7]."""
    d, B = c["d_model"], cloud.shape[0]
    x = w["point_cloud_embedder.feature_encoder.weight"][labels.long()[..., 0]]
    x = x + torch.cat([w["point_cloud_embedder.point_id_embedding"].expand(B, -1, -1),
                       torch.zeros(B, x.shape[1] - c["robot_points"], x.shape[2])], dim=1)
    pos = cloud
    for i in range(3):
        x, pos = set_abstraction_train(w, i, c, pos, x)
    types = w["token_type_embedding.weight"]
    out = []
    for b in range(B):
        points = x[b] + (positional_encoding(pos[b], bounds, d) + types[0])
        joint = q[b] @ w["feature_embedder.weight"].T + w["feature_embedder.bias"] + types[1]
        action = w["action_tokens"][0, 0] + types[2]
        tok = torch.cat([points, joint[None], action[None]], dim=0)
        for l in range(c["n_layers"]):
            tok = encoder_layer(w, l, c, tok)
        enc = torch.nn.functional.layer_norm(tok[-1], (d,), w["encoder.norm.weight"], w["encoder.norm.bias"], 1e-5)
        out.append(enc @ w["action_decoder.weight"].T + w["action_decoder.bias"])
    return torch.stack(out)


def positional_encoding(pos, bounds, d):
    f = math.ceil(d / 6)
    u = 2 * math.pi * ((pos - bounds[0]) / (bounds[1] - bounds[0]) - 0.5)  # [T, 3]
    tau = torch.tensor(10000.0) ** (torch.arange(f, dtype=torch.float32) / f)
    a = (u * math.pi)[:, :, None] / tau  # [T, 3, F]
    e = torch.stack([a.sin(), a.cos()], dim=-1).reshape(pos.shape[0], 6 * f)
    return e[:, :d]


def encoder_layer(w, l, c, x):
    d, h = c["d_model"], c["n_heads"]
    p = f"encoder.layers.{l}"

    def ln(name, v):
        return torch.nn.functional.layer_norm(v, (d,), w[name + ".weight"], w[name + ".bias"], 1e-5)

    def lin(name, v):
        return v @ w[name + ".weight"].T + w[name + ".bias"]

    z = ln(f"{p}.norm_self_attn", x)
    q, k, v = (lin(f"{p}.self_attn.{n}.linear", z).reshape(-1, h, d // h) for n in ("query", "key", "value"))
    scores = torch.einsum("ihd,jhd->ijh", q, k) / math.sqrt(d // h)
    att = torch.einsum("ijh,jhd->ihd", scores.softmax(dim=1), v).reshape(-1, d)
    x = x + lin(f"{p}.self_attn.output", att)
    z = ln(f"{p}.norm_ff", x)
    return x + lin(f"{p}.feed_forward.layer2", torch.nn.functional.gelu(lin(f"{p}.feed_forward.layer1", z)))


def forward(w, c, cloud, labels, q, bounds):
    """One example through MπFormer; returns the stages as a dict."""
    s = {}
    x = w["point_cloud_embedder.feature_encoder.weight"][labels.long().flatten()]
    x[: c["robot_points"]] += w["point_cloud_embedder.point_id_embedding"][0]
    s["point_features"] = x
    pos = cloud
    for i in range(3):
        idx, nbr, count, x, pos = set_abstraction(w, i, c, pos, x)
        s[f"sa{i + 1}.idx"], s[f"sa{i + 1}.nbr"], s[f"sa{i + 1}.count"], s[f"sa{i + 1}.features"], s[f"sa{i + 1}.pos"] = idx, nbr, count, x, pos
    types = w["token_type_embedding.weight"]
    points = x + (positional_encoding(pos, bounds, c["d_model"]) + types[0])
    joint = q @ w["feature_embedder.weight"].T + w["feature_embedder.bias"] + types[1]
    action = w["action_tokens"][0, 0] + types[2]
    tok = torch.cat([points, joint[None], action[None]], dim=0)
    s["tokens"] = tok
    for l in range(c["n_layers"]):
        tok = encoder_layer(w, l, c, tok)
    d = c["d_model"]
    enc = torch.nn.functional.layer_norm(tok[-1], (d,), w["encoder.norm.weight"], w["encoder.norm.bias"], 1e-5)
    s["encoded"] = enc
    s["delta_q"] = enc @ w["action_decoder.weight"].T + w["action_decoder.bias"]
    return s


def random_inputs(c, batch, g):
    """Clouds shaped like the real ones: a robot-sized blob, obstacle slabs, a target blob."""
    r, o, t = c["robot_points"], c["obstacle_points"], c["target_points"]
    robot = torch.rand(batch, r, 3, generator=g) * torch.tensor([0.4, 0.3, 0.9]) + torch.tensor([-0.1, -0.15, 0.0])
    obst = torch.rand(batch, o, 3, generator=g) * torch.tensor([0.8, 1.4, 0.7]) + torch.tensor([0.3, -0.7, 0.0])
    target = torch.rand(batch, t, 3, generator=g) * 0.12 + torch.tensor([0.5, 0.1, 0.4])
    cloud = torch.cat([robot, obst, target], dim=1)
    labels = torch.cat([torch.zeros(batch, r, 1), torch.ones(batch, o, 1), 2 * torch.ones(batch, t, 1)], dim=1)
    q = torch.rand(batch, 7, generator=g) * 2 - 1
    return cloud, labels, q


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", choices=sorted(CONFIGS), default="small")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--train", action="store_true", help="also export one training-mode backward: grad.<name> of L = Σ C ⊙ Δq̃")
    args = ap.parse_args()
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    c = dict(CONFIGS[args.config], **COMMON)
    g = torch.Generator().manual_seed(args.seed)
    w = random_weights(c, g)
    cloud, labels, q = random_inputs(c, args.batch, g)
    bounds = torch.tensor(c["pc_bounds"])
    with torch.no_grad():
        stages = [forward(w, c, cloud[b], labels[b], q[b], bounds) for b in range(args.batch)]
    t = {f"w.{k}": v.float().numpy() for k, v in w.items()}
    t.update(point_cloud=cloud.numpy(), point_cloud_labels=labels.numpy(), q=q.numpy(), bounds=bounds.numpy())
    for name in stages[0]:
        stacked = torch.stack([s[name] for s in stages])
        t[f"stage.{name}"] = stacked.numpy().astype(np.int64 if stacked.dtype == torch.int64 else np.float32)
    if args.train:
        # BatchNorm in training mode (batch statistics), dropout off, no
        # running-statistic tensors in the graph; C is the upstream gradient.
        params = {k: v.clone().requires_grad_(not (k.endswith("running_mean") or k.endswith("running_var"))) for k, v in w.items()}
        delta = forward_train(params, c, cloud, labels, q, bounds)
        C = torch.rand(args.batch, 7, generator=g) * 2 - 1
        (delta * C).sum().backward()
        t["train.C"] = C.numpy()
        t["train.delta_q"] = delta.detach().numpy()
        for k, v in params.items():
            if v.grad is not None:
                t[f"grad.{k}"] = v.grad.numpy().copy()
        # Two optimiser steps on the same batch, as the released training step:
        # clip_grad_norm_(1.0), then AdamW (betas 0.9/0.95, weight decay 1e-4,
        # eps 1e-8) at a constant lr large enough for the updates to show.
        trainable = [v for v in params.values() if v.requires_grad]
        opt = torch.optim.AdamW(trainable, lr=TRAIN_LR, betas=(0.9, 0.95), weight_decay=1e-4, eps=1e-8)
        for step in range(2):
            if step > 0:
                opt.zero_grad()
                (forward_train(params, c, cloud, labels, q, bounds) * C).sum().backward()
            torch.nn.utils.clip_grad_norm_(trainable, 1.0)
            opt.step()
            if step == 0:
                for k, v in params.items():
                    if v.requires_grad:
                        t[f"step1.{k}"] = v.detach().numpy().copy()
        t["train.lr"] = np.array([TRAIN_LR], dtype=np.float32)
        for k, v in params.items():
            if v.requires_grad:
                t[f"step2.{k}"] = v.detach().numpy().copy()
    config = dict(c)
    meta = {"config": json.dumps(config), "source": f"tools/reference/mpiformer_reference.py --config {args.config} --seed {args.seed}, torch {torch.__version__}"}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_safetensors(args.out, t, meta)
    print(f"wrote {args.out}: {len(t)} tensors; delta_q[0] = {stages[0]['delta_q'].tolist()}")


if __name__ == "__main__":
    main()
