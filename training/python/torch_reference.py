#!/usr/bin/env python3
"""PyTorch eager reference of mumi's cross-view diffusion policy, for `mumi bench policy
--compare-pytorch`.

The same network as `training/src/{resnet,unet,policy,schedule}.rs`, written the way
Diffusion Policy's PyTorch code runs it (eager modules, every DDIM step computing its FiLM
projections from `[step embedding ; condition]`), loading mumi's own weights. mumi writes the
folder it reads:

    DIR/net.json            {"policy": PolicyConfig as run.json stores it, "image_crop": px}
    DIR/model.safetensors   the f32 weights, named as mumi's var store names them
    DIR/inputs.safetensors  chest, hand (1, 3, crop, crop) in [0, 1]; state, delta (1, 11)
                            normalised; noise (1, horizon, 11)

and it writes DIR/torch.json: the p50/p95 of the network (encoder + every DDIM step) over
--iters timed calls after a warm-up, the parts, the version and threads, and the chunk it
sampled from the given noise (which mumi compares with its own).

Only `torch` is needed (safetensors are parsed here; no numpy).
"""

import argparse
import json
import math
import struct
import time

import torch
import torch.nn.functional as F
from torch import nn

DTYPES = {"F32": torch.float32, "F64": torch.float64, "BF16": torch.bfloat16,
          "F16": torch.float16, "I64": torch.int64}


def read_safetensors(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = bytearray(f.read())
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        a, b = t["data_offsets"]
        buf = data[a:b]
        out[name] = torch.frombuffer(buf, dtype=DTYPES[t["dtype"]]).reshape(t["shape"]).clone() \
            if b > a else torch.zeros(t["shape"], dtype=DTYPES[t["dtype"]])
    return out


def gn(c, groups):
    return nn.GroupNorm(groups, c, eps=1e-5)


class BasicBlock(nn.Module):
    def __init__(self, c_in, c_out, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = gn(c_out, max(c_out // 16, 1))
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = gn(c_out, max(c_out // 16, 1))
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Module()
            self.downsample.conv = nn.Conv2d(c_in, c_out, 1, stride, 0, bias=False)
            self.downsample.norm = gn(c_out, max(c_out // 16, 1))

    def forward(self, x):
        h = F.relu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        skip = x if self.downsample is None else self.downsample.norm(self.downsample.conv(x))
        return F.relu(h + skip)


def spatial_softmax(maps):
    b, k, h, w = maps.shape
    p = maps.float().reshape(b, k, h * w).softmax(-1)
    lin = lambda n: torch.linspace(-1, 1, n) if n > 1 else torch.zeros(1)
    xs = lin(w).view(1, w).expand(h, w).reshape(h * w)
    ys = lin(h).view(h, 1).expand(h, w).reshape(h * w)
    ex = (p * xs).sum(-1)
    ey = (p * ys).sum(-1)
    return torch.stack([ex, ey], -1).reshape(b, 2 * k)


class ResNet18Gn(nn.Module):
    def __init__(self, width, stem_maxpool, pooling):
        super().__init__()
        self.stem_maxpool = stem_maxpool
        self.pooling = pooling
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.norm1 = gn(width, max(width // 16, 1))
        c_in = width
        for i, (c_out, stride) in enumerate([(width, 1), (2 * width, 2), (4 * width, 2),
                                              (8 * width, 2)]):
            setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(c_in, c_out, stride),
                                                         BasicBlock(c_out, c_out, 1)))
            c_in = c_out
        self.keypoints = None
        if pooling != "avg":
            self.keypoints = nn.Conv2d(8 * width, next(iter(pooling.values()))["keypoints"], 1)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))

    def forward(self, x):
        x = (x - self.mean) / self.std
        x = F.relu(self.norm1(self.conv1(x)))
        if self.stem_maxpool:
            x = F.max_pool2d(x, 3, 2, 1)
        for i in range(4):
            x = getattr(self, f"layer{i + 1}")(x)
        avg = F.adaptive_avg_pool2d(x, 1).flatten(1)
        if self.pooling == "avg":
            return avg
        kp = spatial_softmax(self.keypoints(x))
        return torch.cat([kp, avg], 1) if "spatial_softmax_and_avg" in self.pooling else kp


class Conv1dBlock(nn.Module):
    def __init__(self, c_in, c_out, kernel, groups):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2)
        self.norm = nn.GroupNorm(groups, c_out, eps=1e-5)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class FilmResBlock(nn.Module):
    def __init__(self, cfg, cond_dim, c_in, c_out):
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, cfg["kernel"], cfg["groups"])
        self.block2 = Conv1dBlock(c_out, c_out, cfg["kernel"], cfg["groups"])
        self.film = nn.Linear(cond_dim, 2 * c_out)
        self.residual = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else None
        self.c_out = c_out

    def forward(self, x, cond):
        film = self.film(F.mish(cond)).unsqueeze(-1)
        h = self.block1(x)
        h = h * film[:, :self.c_out] + film[:, self.c_out:]
        h = self.block2(h)
        return h + (x if self.residual is None else self.residual(x))


def sinusoidal(steps, dim):
    half = dim // 2
    scale = math.log(10000.0) / max(half - 1, 1)
    freqs = torch.exp(torch.arange(half, dtype=torch.float32) * -scale)
    args = steps.float().unsqueeze(-1) * freqs.unsqueeze(0)
    return torch.cat([args.sin(), args.cos()], -1)


class Unet(nn.Module):
    def __init__(self, cfg, action_dim, global_cond_dim):
        super().__init__()
        e = cfg["step_embed_dim"]
        cond = e + global_cond_dim
        dims = [action_dim] + cfg["down_dims"]
        pairs = list(zip(dims[:-1], dims[1:]))
        n = len(pairs)
        self.e = e
        self.step_mlp1 = nn.Linear(e, 4 * e)
        self.step_mlp2 = nn.Linear(4 * e, e)
        self.down = nn.ModuleList()
        for i, (c_in, c_out) in enumerate(pairs):
            lvl = nn.Module()
            lvl.res1 = FilmResBlock(cfg, cond, c_in, c_out)
            lvl.res2 = FilmResBlock(cfg, cond, c_out, c_out)
            lvl.downsample = nn.Conv1d(c_out, c_out, 3, 2, 1) if i + 1 < n else None
            self.down.append(lvl)
        mid = cfg["down_dims"][-1]
        self.mid1 = FilmResBlock(cfg, cond, mid, mid)
        self.mid2 = FilmResBlock(cfg, cond, mid, mid)
        self.up = nn.ModuleList()
        for c_in, c_out in reversed(pairs[1:]):
            lvl = nn.Module()
            lvl.res1 = FilmResBlock(cfg, cond, c_out * 2, c_in)
            lvl.res2 = FilmResBlock(cfg, cond, c_in, c_in)
            lvl.upsample = nn.ConvTranspose1d(c_in, c_in, 4, 2, 1)
            self.up.append(lvl)
        start = cfg["down_dims"][0]
        self.final_block = Conv1dBlock(start, start, cfg["kernel"], cfg["groups"])
        self.final_conv = nn.Conv1d(start, action_dim, 1)

    def forward(self, noisy, steps, global_cond):
        emb = self.step_mlp2(F.mish(self.step_mlp1(sinusoidal(steps, self.e))))
        cond = torch.cat([emb, global_cond], -1)
        x = noisy.transpose(1, 2)
        skips = []
        for lvl in self.down:
            x = lvl.res2(lvl.res1(x, cond), cond)
            skips.append(x)
            if lvl.downsample is not None:
                x = lvl.downsample(x)
        x = self.mid2(self.mid1(x, cond), cond)
        for lvl in self.up:
            x = torch.cat([x, skips.pop()], 1)
            x = lvl.upsample(lvl.res2(lvl.res1(x, cond), cond))
        return self.final_conv(self.final_block(x)).transpose(1, 2)


class Policy(nn.Module):
    def __init__(self, p):
        super().__init__()
        pooling = p["encoder_pooling"]
        self.encoder = ResNet18Gn(p["encoder_width"], p["encoder_stem_maxpool"], pooling)
        width = p["encoder_width"]
        if pooling == "avg":
            feats = 8 * width
        else:
            k = next(iter(pooling.values()))["keypoints"]
            feats = 2 * k + (8 * width if "spatial_softmax_and_avg" in pooling else 0)
        d = p["action_dim"]
        self.unet = Unet(p["unet"], d, 2 * feats + 2 * d)
        self.p = p
        s = p["schedule"]
        k = max(s["train_steps"], 1)
        bar = lambda t: math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
        betas = [min(1 - bar((i + 1) / k) / bar(i / k), s["max_beta"]) for i in range(k)]
        self.ac, acc = [], 1.0
        for b in betas:
            acc *= 1 - b
            self.ac.append(acc)
        steps = min(max(s["inference_steps"], 1), k)
        ratio = k // steps
        self.timesteps = [i * ratio for i in reversed(range(steps))]
        self.clip = s["clip_sample"]

    def condition(self, chest, hand, state, delta):
        f = self.encoder(torch.cat([chest, hand], 0)).float()
        b = chest.shape[0]
        if not self.p["state_base_input"]:
            state = state.clone()
            state[:, :3] = 0
        if not self.p["delta_state_input"]:
            delta = torch.zeros_like(delta)
        elif not self.p.get("delta_state_base_input", True):
            delta = delta.clone()
            delta[:, :3] = 0
        return torch.cat([f[:b], f[b:], state, delta], 1)

    def sample(self, cond, noise):
        x = noise
        for i, k in enumerate(self.timesteps):
            kt = torch.full((x.shape[0],), k, dtype=torch.int64)
            eps = self.unet(x, kt, cond)
            a = self.ac[k]
            a_prev = self.ac[self.timesteps[i + 1]] if i + 1 < len(self.timesteps) else 1.0
            x0 = (x - eps * math.sqrt(1 - a)) / math.sqrt(a)
            if self.clip:
                x0 = x0.clamp(-1, 1)
                eps = (x - x0 * math.sqrt(a)) / math.sqrt(1 - a)
            x = x0 * math.sqrt(a_prev) + eps * math.sqrt(1 - a_prev)
        return x


def quantile(v, q):
    v = sorted(v)
    pos = (len(v) - 1) * q
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    net = json.load(open(f"{a.dir}/net.json"))
    policy = Policy(net["policy"]).eval()
    weights = read_safetensors(f"{a.dir}/model.safetensors")
    missing, unexpected = policy.load_state_dict(weights, strict=False)
    missing = [m for m in missing if not m.endswith(("mean", "std"))]
    if missing or unexpected:
        raise SystemExit(f"torch_reference: weights do not match the network: missing "
                         f"{missing[:5]}, unexpected {unexpected[:5]}")
    x = read_safetensors(f"{a.dir}/inputs.safetensors")
    enc, den, tot = [], [], []
    with torch.inference_mode():
        for i in range(a.iters + 1):
            t0 = time.perf_counter()
            cond = policy.condition(x["chest"], x["hand"], x["state"], x["delta"])
            t1 = time.perf_counter()
            chunk = policy.sample(cond, x["noise"])
            t2 = time.perf_counter()
            if i == 0:
                continue  # the warm-up call
            enc.append((t1 - t0) * 1e3)
            den.append((t2 - t1) * 1e3)
            tot.append((t2 - t0) * 1e3)
    out = {
        "torch_version": torch.__version__,
        "threads": torch.get_num_threads(),
        "iters": a.iters,
        "p50_ms": quantile(tot, 0.5),
        "p95_ms": quantile(tot, 0.95),
        "mean_encoder_ms": sum(enc) / len(enc),
        "mean_denoise_ms": sum(den) / len(den),
        "chunk": chunk.flatten().tolist(),
    }
    with open(f"{a.dir}/torch.json", "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
