"""Times Open3D's point-to-point ICP against membrane's (`--example icp`) on the same clouds.

The clouds: a target of N points sampled uniformly on a marker-like surface (a cylinder of
radius 8 mm and length 100 mm with a hemispherical tip), and a source of M points sampled on
the tip half of the same surface, moved by a known rigid transform (5 deg about a tilted axis,
3 mm) with 0.1 mm Gaussian noise. Both registrations start from the identity, run at most
`--iterations` iterations, take every pair as a correspondence (a 1 m distance), and stop early
on convergence by the same rule (Open3D's: absolute changes of fitness and inlier RMSE below
1e-6, its `relative_*` criteria; membrane's `--open3d-criteria 1e-6`), or with
`--no-early-exit` run all iterations.

    python3 -m pip install open3d numpy
    cargo build --release -p membrane-observation --example icp
    python3 crates/observation/scripts/open3d_icp.py [--source-points 300] [--target-points 2000] \
        [--iterations 20] [--seeds 5] [--rounds 5] [--no-early-exit] [--open3d-threads 1] \
        [--anderson-depth 0] [--keep DIR]

Each side is timed `--rounds` times, alternating, and the fastest round of each is reported:
on a shared machine the minimum is what the other load moves least.

Prints one JSON line per seed: {"seed", "open3d_us", "membrane_us", "speedup", "open3d_rmse_m",
"membrane_rmse_m", "open3d_threads"}, then a summary line with the medians.
"""

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time


def sample_surface(rng, n, tip_half_only):
    """Points on a cylinder (z in [0, 0.1]) capped by a hemisphere at z = 0, radius 8 mm."""
    import numpy as np

    r = 0.008
    length = 0.1
    area_cyl = 2 * math.pi * r * (length / 2 if tip_half_only else length)
    area_cap = 2 * math.pi * r * r
    pts = []
    while len(pts) < n:
        if rng.random() < area_cap / (area_cap + area_cyl):
            v = rng.normal(size=3)
            v /= np.linalg.norm(v)
            if v[2] > 0:
                v[2] = -v[2]
            pts.append(r * v)
        else:
            a = rng.uniform(0, 2 * math.pi)
            z = rng.uniform(0, length / 2 if tip_half_only else length)
            pts.append([r * math.cos(a), r * math.sin(a), z])
    return np.array(pts)


def rotation(axis, angle):
    import numpy as np

    axis = np.asarray(axis, dtype=float)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def time_it(f, min_s=0.2, min_runs=5):
    f()
    start = time.perf_counter()
    runs = 0
    while runs < min_runs or time.perf_counter() - start < min_s:
        f()
        runs += 1
    return (time.perf_counter() - start) / runs


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--source-points", type=int, default=300)
    parser.add_argument("--target-points", type=int, default=2000)
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument(
        "--open3d-threads",
        type=int,
        default=1,
        help="OpenMP threads of Open3D's correspondence search (membrane's ICP uses one)",
    )
    parser.add_argument(
        "--example",
        default=str(pathlib.Path(__file__).resolve().parents[3] / "target/release/examples/icp"),
        help="membrane's icp example binary",
    )
    parser.add_argument(
        "--anderson-depth",
        type=int,
        default=0,
        help="membrane's Anderson acceleration (0: plain point-to-point ICP, Open3D's algorithm, "
        "which ends at Open3D's transform; the observation model uses 2)",
    )
    parser.add_argument(
        "--no-early-exit",
        action="store_true",
        help="both run all --iterations (Open3D's criteria at 0, membrane's --no-early-exit): the "
        "same work on every seed. Without it both stop early on Open3D's rule (absolute changes "
        "of fitness and inlier RMSE below 1e-6; membrane's --open3d-criteria 1e-6)",
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="times each side is timed, alternating; the fastest round of each counts (on a "
        "shared machine the minimum is the figure least moved by the other load)",
    )
    parser.add_argument(
        "--keep",
        help="also write the clouds into this directory (sourceN.xyz, targetN.xyz), for the icp example",
    )
    args = parser.parse_args()
    # Before Open3D is imported: OpenMP reads it once.
    os.environ["OMP_NUM_THREADS"] = str(args.open3d_threads)
    import numpy as np
    import open3d as o3d

    if not os.path.exists(args.example):
        sys.exit(f"{args.example} not found: cargo build --release -p membrane-observation --example icp")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            rng = np.random.default_rng(seed)
            target = sample_surface(rng, args.target_points, False)
            source = sample_surface(rng, args.source_points, True)
            rot = rotation([1.0, 0.3, 0.2], math.radians(5))
            source = source @ rot.T + np.array([0.003, -0.001, 0.002])
            source += rng.normal(scale=1e-4, size=source.shape)
            a = pathlib.Path(tmp) / f"source{seed}.xyz"
            b = pathlib.Path(tmp) / f"target{seed}.xyz"
            np.savetxt(a, source)
            np.savetxt(b, target)
            if args.keep:
                os.makedirs(args.keep, exist_ok=True)
                np.savetxt(os.path.join(args.keep, a.name), source)
                np.savetxt(os.path.join(args.keep, b.name), target)

            src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source))
            tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
            stop = 0.0 if args.no_early_exit else 1e-6
            criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
                relative_fitness=stop, relative_rmse=stop, max_iteration=args.iterations
            )
            estimation = o3d.pipelines.registration.TransformationEstimationPointToPoint()

            def run_open3d():
                return o3d.pipelines.registration.registration_icp(
                    src, tgt, 1.0, np.eye(4), estimation, criteria
                )

            def run_ours():
                out = subprocess.run(
                    [
                        args.example,
                        "--source",
                        str(a),
                        "--target",
                        str(b),
                        "--iterations",
                        str(args.iterations),
                        "--anderson-depth",
                        str(args.anderson_depth),
                        "--json",
                    ]
                    + (
                        ["--no-early-exit"]
                        if args.no_early_exit
                        else ["--open3d-criteria", "1e-6"]
                    ),
                    check=True,
                    capture_output=True,
                    text=True,
                )
                return json.loads(out.stdout)

            result = run_open3d()
            open3d_rounds, ours_rounds = [], []
            for _ in range(max(1, args.rounds)):
                open3d_rounds.append(time_it(run_open3d))
                ours = run_ours()
                ours_rounds.append(ours["us_per_registration"])
            open3d_s = min(open3d_rounds)
            ours["us_per_registration"] = min(ours_rounds)
            row = {
                "seed": seed,
                "open3d_us": open3d_s * 1e6,
                "membrane_us": ours["us_per_registration"],
                "speedup": open3d_s * 1e6 / ours["us_per_registration"],
                "open3d_rmse_m": result.inlier_rmse,
                "membrane_rmse_m": ours["rmse_m"],
                "membrane_iterations": ours["iterations"],
                "open3d_threads": args.open3d_threads,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(
        json.dumps(
            {
                "median_open3d_us": statistics.median(r["open3d_us"] for r in rows),
                "median_membrane_us": statistics.median(r["membrane_us"] for r in rows),
                "median_speedup": statistics.median(r["speedup"] for r in rows),
            }
        )
    )


if __name__ == "__main__":
    main()
