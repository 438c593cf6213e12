"""Times pytorch_mppi's `command` on the gym pendulum, for comparison with `membrane-mppi`.

The same problem as `cargo bench -p membrane-mppi --bench mppi` (pytorch_mppi's own pendulum
test: g = 10, m = 1, l = 1, dt = 0.05, torque clamped to 2, speed clamped to 8, noise
covariance 10, lambda 1, cost angle_normalize(theta)^2 + 0.1 thetadot^2), on the CPU, in
float64 like ours.

    python3 -m pip install torch pytorch-mppi  # PyPI torch on Linux is the CUDA build, several GB
    python3 crates/mppi/scripts/pytorch_mppi_pendulum.py [--samples 100 1000] [--horizon 15]

Prints one JSON line per K: {"samples", "horizon", "us_per_command", "threads"}.
"""

import argparse
import json
import math
import time

import torch
from pytorch_mppi import MPPI


def angle_normalize(x):
    return ((x + math.pi) % (2 * math.pi)) - math.pi


def dynamics(state, perturbed_action):
    g, m, l, dt = 10.0, 1.0, 1.0, 0.05
    th = state[:, 0].view(-1, 1)
    thdot = state[:, 1].view(-1, 1)
    u = torch.clamp(perturbed_action[:, 0].view(-1, 1), -2.0, 2.0)
    newthdot = thdot + (-3 * g / (2 * l) * torch.sin(th + math.pi) + 3.0 / (m * l**2) * u) * dt
    newth = th + newthdot * dt
    newthdot = torch.clamp(newthdot, -8, 8)
    return torch.cat((newth, newthdot), dim=1)


def running_cost(state, action):
    theta = state[:, 0]
    theta_dt = state[:, 1]
    return angle_normalize(theta) ** 2 + 0.1 * theta_dt**2


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--samples", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--commands", type=int, default=300)
    args = parser.parse_args()
    torch.manual_seed(0)
    dtype = torch.double
    for k in args.samples:
        ctrl = MPPI(
            dynamics,
            running_cost,
            2,
            torch.tensor([[10.0]], dtype=dtype),
            num_samples=k,
            horizon=args.horizon,
            lambda_=1.0,
            u_min=torch.tensor([-2.0], dtype=dtype),
            u_max=torch.tensor([2.0], dtype=dtype),
        )
        state = torch.tensor([math.pi, 1.0], dtype=dtype)
        for _ in range(20):
            ctrl.command(state)
        start = time.perf_counter()
        for _ in range(args.commands):
            ctrl.command(state)
        us = (time.perf_counter() - start) / args.commands * 1e6
        print(
            json.dumps(
                {
                    "samples": k,
                    "horizon": args.horizon,
                    "us_per_command": us,
                    "threads": torch.get_num_threads(),
                }
            )
        )


if __name__ == "__main__":
    main()
