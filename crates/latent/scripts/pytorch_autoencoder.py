"""The tactile autoencoder of `membrane-latent` in PyTorch, for timing side by side (not in CI).

Same architecture (see `Architecture` in crates/latent/src/model.rs), same batch (64), same
optimiser (Adam, lr 1e-3, betas 0.9/0.999, no weight decay), same kind of data (smooth imprint
blobs, 2 x 20 x 25). It also loads a checkpoint written by `membrane-latent` (its key names
are this module's `state_dict` names) and checks a decode.

    pip install torch safetensors numpy
    python crates/latent/scripts/pytorch_autoencoder.py [--arch paper|compact12|...] [--maps 4000]
        [--epochs 2] [--threads 1] [--checkpoint DIR/latent.safetensors]

Prints one JSON line per architecture: {"arch", "threads", "epoch_s" (mean over the epochs
after the first), "decode200_ms", "train_maps"}.
"""

import argparse
import json
import math
import time

import numpy as np
import torch
from torch import nn

ROWS, COLS, SIDES = 20, 25, 2


def arch_preset(name):
    if name == "paper":
        return dict(enc=[16, 32, 64], enc_s=[1, 1, 2], dec=[64, 32], dec_s=[1, 2], kernel=5, latent=15)
    if name.startswith("compact"):
        w = int(name[len("compact"):])
        return dict(enc=[16, 32, 32], enc_s=[1, 2, 2], dec=[w, w], dec_s=[2, 2], kernel=5, latent=15)
    raise ValueError(name)


def conv_out(n, k, s, p):
    return (n + 2 * p - k) // s + 1


class Encoder(nn.Module):
    def __init__(self, a):
        super().__init__()
        k, p = a["kernel"], a["kernel"] // 2
        h, w, cin = ROWS, COLS, SIDES
        for i, (c, s) in enumerate(zip(a["enc"], a["enc_s"])):
            setattr(self, f"conv{i + 1}", nn.Conv2d(cin, c, k, stride=s, padding=p, bias=False))
            setattr(self, f"bn{i + 1}", nn.BatchNorm2d(c))
            h, w, cin = conv_out(h, k, s, p), conv_out(w, k, s, p), c
        self.linear = nn.Linear(cin * h * w, a["latent"])

    def forward(self, x):
        for i in range(3):
            x = torch.relu(getattr(self, f"bn{i + 1}")(getattr(self, f"conv{i + 1}")(x)))
        return self.linear(x.flatten(1))


class Decoder(nn.Module):
    def __init__(self, a):
        super().__init__()
        k, p = a["kernel"], a["kernel"] // 2
        d0, d1 = a["dec"]
        s0, s1 = a["dec_s"]
        h2, w2 = ROWS, COLS
        h1, w1 = conv_out(h2, k, s1, p), conv_out(w2, k, s1, p)
        h0, w0 = conv_out(h1, k, s0, p), conv_out(w1, k, s0, p)
        self.shape0 = (d0, h0, w0)
        op = lambda big, small, s: big - ((small - 1) * s - 2 * p + k)
        self.linear = nn.Linear(a["latent"], d0 * h0 * w0)
        self.bn0 = nn.BatchNorm2d(d0)
        self.tconv1 = nn.ConvTranspose2d(d0, d1, k, stride=s0, padding=p, output_padding=(op(h1, h0, s0), op(w1, w0, s0)), bias=False)
        self.bn1 = nn.BatchNorm2d(d1)
        self.tconv2 = nn.ConvTranspose2d(d1, SIDES, k, stride=s1, padding=p, output_padding=(op(h2, h1, s1), op(w2, w1, s1)))

    def forward(self, z):
        x = self.linear(z).view(-1, *self.shape0)
        x = torch.relu(self.bn0(x))
        x = torch.relu(self.bn1(self.tconv1(x)))
        return self.tconv2(x)


class Autoencoder(nn.Module):
    def __init__(self, a):
        super().__init__()
        self.encoder = Encoder(a)
        self.decoder = Decoder(a)

    def forward(self, x):
        return self.decoder(self.encoder(x))


def imprint_maps(n, seed):
    """Smooth imprint blobs like `membrane_latent::synthetic` (not bit-identical)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:ROWS, 0:COLS].astype(np.float32)
    out = np.zeros((n, SIDES, ROWS, COLS), np.float32)
    for i in range(n):
        for _ in range(rng.integers(1, 4)):
            cy, cx = rng.uniform(2, ROWS - 2), rng.uniform(2, COLS - 2)
            sa, sb = rng.uniform(1.5, 6.0, 2)
            ang = rng.uniform(0, math.pi)
            depth = rng.uniform(0.5e-3, 8e-3)
            for side in range(2):
                ccx = cx if side == 0 else COLS - 1 - cx + rng.uniform(-1, 1)
                s = math.sin(ang) * (1 if side == 0 else -1)
                c = math.cos(ang)
                x, y = xx - ccx, yy - cy
                u, v = c * x + s * y, -s * x + c * y
                amp = depth if side == 0 else depth * rng.uniform(0.7, 1.3)
                out[i, side] += amp * np.exp(-0.5 * (u * u / sa**2 + v * v / sb**2))
        out[i] += rng.uniform(-5e-5, 5e-5, (SIDES, ROWS, COLS)).astype(np.float32)
    return out


def time_arch(name, maps, epochs, batch):
    torch.manual_seed(0)
    model = Autoencoder(arch_preset(name))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, betas=(0.9, 0.999), weight_decay=0.0)
    x_all = torch.from_numpy(maps)
    x_all = (x_all - x_all.mean()) / x_all.std()
    n = x_all.shape[0]
    times = []
    for _ in range(epochs):
        perm = torch.randperm(n)
        t0 = time.perf_counter()
        model.train()
        for b in range(0, n, batch):
            idx = perm[b : b + batch]
            if len(idx) < 2:
                continue
            x = x_all[idx]
            loss = torch.mean((model(x) - x) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        times.append(time.perf_counter() - t0)
    model.eval()
    z = torch.randn(200, 15)
    with torch.no_grad():
        for _ in range(3):
            model.decoder(z)
        reps = 20
        t0 = time.perf_counter()
        for _ in range(reps):
            model.decoder(z)
        decode_ms = (time.perf_counter() - t0) / reps * 1e3
    timed = times[1:] if len(times) > 1 else times
    return dict(arch=name, threads=torch.get_num_threads(), epoch_s=sum(timed) / len(timed), decode200_ms=decode_ms, train_maps=n)


def check_checkpoint(path):
    """Loads a membrane-latent checkpoint and prints its config and one decode."""
    from safetensors.torch import load_file

    cfg = json.load(open(path.rsplit(".", 1)[0] + ".json"))
    a = cfg["architecture"]
    model = Autoencoder(dict(enc=a["encoder_channels"], enc_s=a["encoder_strides"], dec=a["decoder_channels"], dec_s=a["decoder_strides"], kernel=a["kernel"], latent=a["latent_dim"]))
    missing, unexpected = model.load_state_dict(load_file(path), strict=False)
    assert not unexpected and all(k.endswith("num_batches_tracked") for k in missing), (missing, unexpected)
    model.eval()
    norm = cfg["normalisation"]
    with torch.no_grad():
        maps_m = model.decoder(torch.zeros(1, a["latent_dim"])) * norm["std_m"] + norm["mean_m"]
    print(json.dumps({"checkpoint": path, "decode_of_zero_latent_mean_m": float(maps_m.mean())}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", nargs="+", default=["paper", "compact12"])
    ap.add_argument("--maps", type=int, default=4000)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--checkpoint")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        check_checkpoint(args.checkpoint)
    maps = imprint_maps(args.maps, 0)
    train = maps[: int(round(args.maps * 0.8))]
    for name in args.arch:
        print(json.dumps(time_arch(name, train, args.epochs, 64)), flush=True)


if __name__ == "__main__":
    main()
