#!/usr/bin/env python3
"""A fair PyTorch CPU timing baseline for MπFormer and MπNets.

    python3 tools/reference/bench_torch.py --model mpiformer --config full --batches 1,16 --reps 5 --threads 2
    python3 tools/reference/bench_torch.py --model mpinets --config small --batches 1,16 --reps 5 --threads 2 --train

The reference modules beside this file are written for clarity (a Python loop
per FPS centre and per ball), so timing them would flatter any engine compared
with them. The official models run vectorised PyTorch: batched MLPs over every
edge, compiled FPS / ball query. This file runs the same math as the
references, batched over examples and vectorised over centres, points and
edges, and checks itself against the references' `forward` before timing:

- FPS: a torch loop over the k picks, each on the whole [B, N] batch (running
  minimum distance, argmax = first maximum, start at index 0 — the references'
  init and tie-breaking). This is the one Python loop left; the official
  models run it in C++ (torch_cluster / pointnet2_ops), so its per-op dispatch
  is a handicap for torch at batch 1.
- Distances are computed on planar [B, N] coordinates, summed x, y, z left
  to right — bitwise the references' ((p − c) ** 2).sum(-1).
- Ball query: squared distances [B, k, N] (in chunks of centres to bound
  memory) < r², the hits listed by nonzero (in index order per centre), the
  first `max_neighbours` of each kept by a cumsum-derived rank. Brute force,
  O(k·N): on CPU torch_cluster's radius uses a KD-tree (nanoflann), so in the
  6272-point SA1 this is another handicap for torch; on GPU both are brute force.
- MπFormer's SA MLP runs on the packed valid edges only, then a scatter-max per
  centre: what PyG's PointNetConv does (it never computes empty slots; a
  dense padded tensor would do up to 64× the work in the small-radius SA1).
- MπNets' SA MLP runs dense over all `nsample` slots with the empty ones
  filled with the first neighbour, as pointnet2_ops' grouping + 1×1 conv do.
- The transformer runs on [B, T, d] with scaled_dot_product_attention.
- Linear / BatchNorm / conv-as-linear layers use the fused F.linear and
  F.batch_norm the official modules call, not the references' spelled-out
  `h @ W.T + b` and (h − μ) / √(σ² + ε) · γ + β (same math, fewer passes).

One JSON object goes to stdout; the self-check's lines go to stderr.

With --serve the script times nothing by itself: after the self-check it
prints one JSON header line and then answers requests on stdin, one line
each, so that a caller can interleave its own repetitions with PyTorch's
(`avoid bench hz --torch` does: on a shared VM the speed drifts by tens of
per cent within a minute, and only paired samples give a fair ratio):

    forward B   ->  {"batch": B, "ms": ...}   (the first request at a batch is
                                               preceded by an untimed warm-up)
    quit / EOF  ->  exit 0
"""

import argparse
import json
import math
import os
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, ".."))  # the references import st_io from tools/
import mpiformer_reference as former_ref  # noqa: E402
import mpinets_reference as nets_ref  # noqa: E402

PARITY_TOL = 1e-4
# Elements of each [B, kc, N] ball-query temporary per chunk of centres: 1 MiB
# of f32, so the five elementwise passes run in cache rather than streaming RAM.
BALL_CHUNK_ELEMS = 1 << 18

# The Rust benches' `small_on_robot()` sizes (src/model/config.rs,
# src/model/mpinets/config.rs): the robot's own 2048 / 128 point sets with 512
# obstacle points. The references have no such config; these are the
# references' small configs with those counts (and MπNets' 256 / 64 centres).
SMALL_ON_ROBOT = {
    "mpiformer": dict(former_ref.CONFIGS["small"], robot_points=2048, obstacle_points=512, target_points=128),
    "mpinets": dict(nets_ref.CONFIGS["small"], robot_points=2048, obstacle_points=512, target_points=128, sa_centres=[256, 64]),
}


def config(model, name):
    ref = former_ref if model == "mpiformer" else nets_ref
    base = SMALL_ON_ROBOT[model] if name == "small_on_robot" else ref.CONFIGS[name]
    return dict(base, **ref.COMMON)


# ---------------------------------------------------------------- point ops


def gather(t, idx):
    """t [B, N, C], idx [B, ...] → [B, ..., C]: per-example row gather."""
    b = torch.arange(t.shape[0]).view(-1, *([1] * (idx.dim() - 1)))
    return t[b, idx]


def planar(pos):
    """[B, N, 3] → [3, B, N]: each coordinate contiguous, so the distance ops run
    on flat rows (a 3-wide last dim makes every elementwise op ~10× slower)."""
    return pos.permute(2, 0, 1).contiguous()


def sq_dist(xyz, c):
    """Squared distances from the points xyz ([3, B, ..., N], planar) to c ([B, ..., 3]).

    Summed x, y, z left to right: bitwise what the references'
    ((pos − c) ** 2).sum(-1) gives, so FPS picks and ball edges are identical."""
    sq = (xyz - c.movedim(-1, 0)[..., None]) ** 2  # one op over all three coordinates
    return (sq[0] + sq[1]) + sq[2]


def fps(pos, k, init, skip=None):
    """Batched FPS: pos [B, N, 3] → [B, k] indices, starting at 0.

    `init` is the running distance's start (MπFormer 5e4, MπNets 1e10); `skip`
    [B, N] marks points never picked and never updated (MπNets' |p|² <= 1e-3).
    torch.argmax returns the first maximum, the references' tie-break."""
    B, N, _ = pos.shape
    xyz, flat = planar(pos), pos.reshape(B * N, 3)
    offset = torch.arange(B) * N  # row of each example's point 0 in `flat`
    dist = torch.full((B, N), init)
    idx = torch.zeros(B, k, dtype=torch.int64)
    last = idx[:, 0]
    never = torch.full((B, N), -1.0)
    # Per pick ~6 small ops on [B, N]: the Python dispatch, not the math, is the cost at batch 1.
    for i in range(1, k):
        d = sq_dist(xyz, flat.index_select(0, last + offset))  # [B, N] from each example's last pick
        if skip is None:
            torch.minimum(dist, d, out=dist)
            last = torch.argmax(dist, dim=1)
        else:
            dist = torch.where(skip, dist, torch.minimum(dist, d))
            last = torch.argmax(torch.where(skip, never, dist), dim=1)
        idx[:, i] = last
    return idx


def ball_query(pos, centres, r, max_n):
    """First `max_n` sources by index with ‖p − c‖² < r², as packed edges.

    Returns (b, ci, j, slot) — example, centre, source, and the source's rank
    among its centre's hits (< max_n) — and count [B, k]. nonzero lists the
    hits of a row in index order, so a hit's rank is its position minus the
    row's start (a cumsum of the row counts): no sort over N. Chunked over
    centres so each [B, kc, N] temporary stays in cache; the edge order across
    chunks does not matter to the callers."""
    B, N, _ = pos.shape
    k = centres.shape[1]
    xyz = planar(pos)[:, :, None, :]  # [3, B, 1, N]
    kc = max(1, BALL_CHUNK_ELEMS // (B * N))
    edges, count = [], []
    for c0 in range(0, k, kc):
        inside = sq_dist(xyz, centres[:, c0 : c0 + kc]) < r * r  # [B, kc, N]
        b, cl, j = inside.nonzero(as_tuple=True)  # row-major: by example, centre, then index
        rows = inside.shape[1]
        row = b * rows + cl
        n = torch.bincount(row, minlength=B * rows)  # hits per (example, centre), O(hits)
        start = n.cumsum(0) - n
        slot = torch.arange(len(row)) - start[row]
        keep = slot < max_n
        edges.append((b[keep], cl[keep] + c0, j[keep], slot[keep]))
        count.append(n.clamp(max=max_n).view(B, rows))
    return [torch.cat(e) for e in zip(*edges)], torch.cat(count, 1)


# ---------------------------------------------------------------- MπFormer


def former_mlp(w, p, h, train):
    """Linear → BatchNorm → ReLU twice, then Linear: the reference's mlp
    (eval: running statistics) or mlp_train (batch statistics, biased
    variance), through the fused ops the official nn.Linear / BatchNorm1d call
    instead of the reference's five elementwise passes per norm."""
    for l in range(3):
        h = F.linear(h, w[f"{p}.lins.{l}.weight"], w[f"{p}.lins.{l}.bias"])
        if l < 2:
            m = f"{p}.norms.{l}.module"
            stats = (None, None) if train else (w[m + ".running_mean"], w[m + ".running_var"])
            h = F.relu(F.batch_norm(h, *stats, w[m + ".weight"], w[m + ".bias"], training=train, eps=1e-5))
    return h


def former_embed_points(w, c, labels):
    """Label embedding for every point, plus the per-index id embedding on the robot points."""
    x = w["point_cloud_embedder.feature_encoder.weight"][labels.long()[..., 0]]  # [B, N, F]
    r = c["robot_points"]
    return torch.cat([x[:, :r] + w["point_cloud_embedder.point_id_embedding"], x[:, r:]], dim=1)


def former_set_abstraction(w, i, c, pos, x, train):
    """FPS, ball query, the MLP on the packed edges [x_j, pos_j − pos_i], max per centre."""
    B, N, _ = pos.shape
    k = math.ceil(c["sa_ratio"] * N)
    with torch.no_grad():  # indices only: no gradient flows through the point ops
        idx = fps(pos, k, 5e4)
        centres = gather(pos, idx)
        (b, ci, j, _), _ = ball_query(pos, centres, c["sa_radii"][i], c["max_neighbours"])
    msg = torch.cat([x[b, j], pos[b, j] - centres[b, ci]], dim=1)
    p = f"point_cloud_embedder.sa{i + 1}_module.conv.local_nn"
    h = former_mlp(w, p, msg, train)  # training: BatchNorm over all edges of the batch, as PyG
    owner = (b * k + ci)[:, None].expand_as(h)
    out = torch.full((B * k, h.shape[1]), -math.inf).scatter_reduce(0, owner, h, "amax", include_self=False)
    return out.view(B, k, -1), centres


def former_tokens(w, c, x, pos, q, bounds):
    """Point tokens (+ 3-D positional encoding), the joint token, the action token: [B, T, d]."""
    B, P, d = x.shape
    types = w["token_type_embedding.weight"]
    pe = former_ref.positional_encoding(pos.reshape(B * P, 3), bounds, d).view(B, P, d)
    points = x + (pe + types[0])
    joint = q @ w["feature_embedder.weight"].T + w["feature_embedder.bias"] + types[1]
    action = (w["action_tokens"][0, 0] + types[2]).expand(B, 1, d)
    return torch.cat([points, joint[:, None], action], dim=1)


def former_encoder_layer(w, l, c, x):
    """Pre-norm layer on [B, T, d]: multi-head self-attention, then GELU feed-forward."""
    B, T, d = x.shape
    h = c["n_heads"]
    p = f"encoder.layers.{l}"

    def ln(name, v):
        return F.layer_norm(v, (d,), w[name + ".weight"], w[name + ".bias"], 1e-5)

    def lin(name, v):
        return F.linear(v, w[name + ".weight"], w[name + ".bias"])

    z = ln(f"{p}.norm_self_attn", x)
    q, k, v = (lin(f"{p}.self_attn.{n}.linear", z).view(B, T, h, d // h).transpose(1, 2) for n in ("query", "key", "value"))
    att = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(B, T, d)  # scale 1/√(d/h)
    x = x + lin(f"{p}.self_attn.output", att)
    z = ln(f"{p}.norm_ff", x)
    return x + lin(f"{p}.feed_forward.layer2", F.gelu(lin(f"{p}.feed_forward.layer1", z)))


def former_forward(w, c, cloud, labels, q, bounds, train=False):
    """The batch through MπFormer: cloud [B, N, 3], labels [B, N, 1], q [B, 7] → Δq [B, 7]."""
    x, pos = former_embed_points(w, c, labels), cloud
    for i in range(3):
        x, pos = former_set_abstraction(w, i, c, pos, x, train)
    tok = former_tokens(w, c, x, pos, q, bounds)
    for l in range(c["n_layers"]):
        tok = former_encoder_layer(w, l, c, tok)
    d = c["d_model"]
    enc = F.layer_norm(tok[:, -1], (d,), w["encoder.norm.weight"], w["encoder.norm.bias"], 1e-5)
    return F.linear(enc, w["action_decoder.weight"], w["action_decoder.bias"])


# ---------------------------------------------------------------- MπNets


def nets_linear(w, name, h):
    return F.linear(h, w[name + ".weight"], w[name + ".bias"])


def nets_shared_mlp(w, i, h):
    """The reference's shared_mlp (three 1×1 convs, LeakyReLU after each) as
    fused linears on channels-last [..., C]."""
    for name in ["0", "2", "4"]:
        p = f"point_cloud_encoder.SA_modules.{i}.mlps.0.{name}"
        h = F.leaky_relu(F.linear(h, w[p + ".weight"][:, :, 0, 0], w[p + ".bias"]), nets_ref.SLOPE)
    return h


def nets_set_abstraction(w, i, c, pos, x):
    """FPS (skipping the origin points), ball query with fill-with-first, the
    dense shared MLP over [(p_j − c_i) / r, x_j], max over the slots."""
    k, r, ns = c["sa_centres"][i], c["sa_radii"][i], c["max_neighbours"]
    with torch.no_grad():
        idx = fps(pos, k, 1e10, skip=(pos * pos).sum(-1) <= 1e-3)
        centres = gather(pos, idx)
        (b, ci, j, slot), count = ball_query(pos, centres, r, ns)
        nbr = torch.zeros(pos.shape[0], k, ns, dtype=torch.int64)
        nbr[b, ci, slot] = j
        # Unused slots repeat the first hit (every centre hits itself, so there is one).
        nbr = torch.where(torch.arange(ns) < count[..., None], nbr, nbr[..., :1])
    grouped = torch.cat([(gather(pos, nbr) - centres[:, :, None, :]) / r, gather(x, nbr)], dim=-1)
    return nets_shared_mlp(w, i, grouped).max(dim=2).values, centres


def nets_point_code(w, c, pos, x):
    """SA3 over all centres (absolute xyz), max over them, then fc with GroupNorm + LeakyReLU."""
    g = nets_shared_mlp(w, 2, torch.cat([pos, x], dim=-1)).max(dim=1).values  # [B, C]
    p = "point_cloud_encoder.fc_layer"
    h = nets_linear(w, f"{p}.0", g)
    h = F.leaky_relu(F.group_norm(h, c["groups"], w[f"{p}.1.weight"], w[f"{p}.1.bias"]), nets_ref.SLOPE)
    h = nets_linear(w, f"{p}.3", h)
    h = F.leaky_relu(F.group_norm(h, c["groups"], w[f"{p}.4.weight"], w[f"{p}.4.bias"]), nets_ref.SLOPE)
    return nets_linear(w, f"{p}.6", h)


def nets_mlp(w, key, widths, h):
    """Linear layers with LeakyReLU between (none after the last)."""
    n = len(widths) - 1
    for l in range(n):
        h = nets_linear(w, f"{key}.{2 * l}", h)
        if l + 1 < n:
            h = F.leaky_relu(h, nets_ref.SLOPE)
    return h


def nets_forward(w, c, xyz, q):
    """The batch through MπNets: xyz [B, N, 4] (x, y, z, label), q [B, 7] → Δq [B, 7]."""
    pos, x = xyz[..., :3], xyz[..., 3:4]
    for i in range(2):
        x, pos = nets_set_abstraction(w, i, c, pos, x)
    pc = nets_point_code(w, c, pos, x)
    joint = nets_mlp(w, "feature_encoder", c["joint_encoder"], q)
    return nets_mlp(w, "decoder", c["decoder"], torch.cat([pc, joint], dim=1))


# ---------------------------------------------------------------- the two models behind one interface


class Model:
    """Weights, inputs and forward of one model at one config, seeded like the references' exporters."""

    def __init__(self, model, c, seed=0):
        self.model, self.c = model, c
        self.ref = former_ref if model == "mpiformer" else nets_ref
        self.g = torch.Generator().manual_seed(seed)
        self.w = self.ref.random_weights(c, self.g)
        self.bounds = torch.tensor(c["pc_bounds"]) if model == "mpiformer" else None

    def inputs(self, batch):
        return self.ref.random_inputs(self.c, batch, self.g)

    def forward(self, w, inputs, train=False):
        if self.model == "mpiformer":
            cloud, labels, q = inputs
            return former_forward(w, self.c, cloud, labels, q, self.bounds, train)
        xyz, q = inputs
        return nets_forward(w, self.c, xyz, q)  # no BatchNorm or dropout: train = eval

    def reference(self, inputs, b):
        """The clarity reference's Δq for example b."""
        if self.model == "mpiformer":
            cloud, labels, q = inputs
            return former_ref.forward(self.w, self.c, cloud[b], labels[b], q[b], self.bounds)["delta_q"]
        xyz, q = inputs
        return nets_ref.forward(self.w, self.c, xyz[b], q[b])["delta_q"]

    def trainable(self, name):
        return not (name.endswith("running_mean") or name.endswith("running_var"))


# ---------------------------------------------------------------- self-check and timing


def self_check(model, batch=2):
    """The vectorised forward against the reference's per example, on the reference's small config."""
    m = Model(model, config(model, "small"))
    inputs = m.inputs(batch)
    with torch.inference_mode():
        fast = m.forward(m.w, inputs)
        ref = torch.stack([m.reference(inputs, b) for b in range(batch)])
    err = (fast - ref).abs().max().item()
    print(f"parity {model} small, batch {batch}: max |Δq − ref| = {err:.3g} (|Δq| up to {ref.abs().max().item():.3g})", file=sys.stderr)
    out = {"max_parity_error": err}
    if model == "mpiformer":
        # Training-mode forward (BatchNorm on batch statistics) against the reference's forward_train.
        cloud, labels, q = inputs
        with torch.no_grad():
            fast_t = m.forward(m.w, inputs, train=True)
            ref_t = former_ref.forward_train(m.w, m.c, cloud, labels, q, m.bounds)
        out["max_train_parity_error"] = (fast_t - ref_t).abs().max().item()
        print(f"parity {model} small, batch {batch}, training mode: max |Δq − ref| = {out['max_train_parity_error']:.3g}", file=sys.stderr)
    return out


def summarise(ms):
    return {"p50_ms": statistics.median(ms), "p99_ms": float(np.percentile(ms, 99)), "min_ms": min(ms)}


def time_forward(m, batch, reps):
    inputs = m.inputs(batch)
    ms = []
    with torch.inference_mode():
        m.forward(m.w, inputs)  # warm-up: allocator, thread pool, kernels' first touch
        for _ in range(reps):
            t0 = time.perf_counter()
            m.forward(m.w, inputs)
            ms.append((time.perf_counter() - t0) * 1e3)
    return dict(batch=batch, **summarise(ms))


def time_train(m, batch, reps):
    """One step: forward (training mode, dropout off), loss mean(Δq²), backward,
    clip_grad_norm_(1.0), AdamW (betas 0.9 / 0.95, weight decay 1e-4)."""
    params = {k: v.clone().requires_grad_(m.trainable(k)) for k, v in m.w.items()}
    trainable = [v for v in params.values() if v.requires_grad]
    opt = torch.optim.AdamW(trainable, lr=1e-4, betas=(0.9, 0.95), weight_decay=1e-4, eps=1e-8)
    inputs = m.inputs(batch)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = (m.forward(params, inputs, train=True) ** 2).mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(trainable, 1.0)
        opt.step()

    step()  # warm-up, and AdamW's state allocated
    ms = []
    for _ in range(reps):
        t0 = time.perf_counter()
        step()
        ms.append((time.perf_counter() - t0) * 1e3)
    s = summarise(ms)
    return {"train_batch": batch, "train_ms": s["p50_ms"], "train_min_ms": s["min_ms"], "train_p99_ms": s["p99_ms"]}


def serve(m, header):
    """Answer `forward B` requests on stdin until `quit` or EOF (module docstring)."""
    print(json.dumps(header), flush=True)
    cached = {}
    with torch.inference_mode():
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            if words[0] == "quit":
                break
            if words[0] != "forward" or len(words) != 2 or not words[1].isdigit() or int(words[1]) < 1:
                print(json.dumps({"error": f"unknown request {line.strip()!r}"}), flush=True)
                continue
            batch = int(words[1])
            if batch not in cached:
                cached[batch] = m.inputs(batch)
                m.forward(m.w, cached[batch])  # warm-up, as in time_forward
            t0 = time.perf_counter()
            m.forward(m.w, cached[batch])
            print(json.dumps({"batch": batch, "ms": (time.perf_counter() - t0) * 1e3}), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=["mpiformer", "mpinets"], required=True)
    ap.add_argument("--config", choices=["full", "small", "small_on_robot"], default="full",
                    help="the references' full / small configs, or the Rust small_on_robot() sizes")
    ap.add_argument("--batches", default="1,16", help="comma-separated batch sizes")
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions per batch (after one warm-up)")
    ap.add_argument("--threads", type=int, default=max(1, os.cpu_count() or 1))
    ap.add_argument("--train", action="store_true", help="also time one training step")
    ap.add_argument("--train-batch", type=int, help="batch of the training step (default: the largest of --batches)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--serve", action="store_true", help="answer timing requests on stdin (module docstring)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    batches = [int(b) for b in args.batches.split(",") if b]

    check = self_check(args.model)
    bad = {k: v for k, v in check.items() if not v <= PARITY_TOL}  # `not <=` also catches NaN
    if bad:
        print(f"parity FAILED (tolerance {PARITY_TOL}): {bad}", file=sys.stderr)
        sys.exit(1)

    m = Model(args.model, config(args.model, args.config), args.seed)
    if args.serve:
        serve(m, {"torch": torch.__version__, "threads": torch.get_num_threads(), "model": args.model,
                  "config": args.config, **check})
        return
    out = {"torch": torch.__version__, "threads": torch.get_num_threads(), "model": args.model, "config": args.config,
           "rows": [time_forward(m, b, args.reps) for b in batches], **check}
    if args.train:
        out.update(time_train(m, args.train_batch or max(batches), args.reps))
        out["train_note"] = (
            "forward in training mode (MpiFormer: BatchNorm on the batch's edge statistics; MpiNets has no "
            "BatchNorm; dropout off), loss mean(dq^2), backward, clip_grad_norm_(1.0), AdamW(lr 1e-4, betas "
            "0.9/0.95, wd 1e-4) step; inputs precomputed (no cloud generation); train_ms is the p50 over --reps steps"
        )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
