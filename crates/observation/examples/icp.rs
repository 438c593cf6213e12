//! Point-to-point ICP between two point files.
//!
//! ```text
//! cargo run --release -p membrane-observation --example icp -- \
//!     --source A.xyz --target B.xyz [--iterations 20] [--json]
//! ```
//!
//! Each file holds one `x y z` point per line (blank lines and `#` comments are skipped). The
//! target is searched as a point cloud through a kd-tree; registration is the full SE(3) variant
//! from the identity. Prints the 4x4 transform taking source points onto the target, the inlier
//! RMSE (inliers: pairs closer than `--max-correspondence`, all pairs by default) and the time
//! per registration, averaged over repeated runs.

use anyhow::{Context, bail};
use clap::Parser;
use membrane_core::math::{Point3, Pose3};
use membrane_observation::icp::register;
use membrane_observation::{IcpConfig, IcpVariant, PointCloudSurface};
use membrane_output::outln;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(about = "Point-to-point ICP between two x y z point files")]
struct Args {
    /// Points to move, one `x y z` per line.
    #[arg(long)]
    source: PathBuf,
    /// Points to register onto, one `x y z` per line.
    #[arg(long)]
    target: PathBuf,
    /// ICP iterations.
    #[arg(long, default_value_t = 20)]
    iterations: usize,
    /// Pairs farther apart than this (metres) are outliers.
    #[arg(long)]
    max_correspondence: Option<f64>,
    /// Anderson acceleration depth (0: plain ICP, Open3D's iteration).
    #[arg(long, default_value_t = IcpConfig::default().anderson_depth)]
    anderson_depth: usize,
    /// Run all `--iterations` (no convergence test; every tolerance zero): the same work as
    /// Open3D with its convergence criteria at zero.
    #[arg(long, conflicts_with = "open3d_criteria")]
    no_early_exit: bool,
    /// Stop on Open3D's rule only: the inlier RMSE changes by less than this (metres,
    /// absolute) with the same inliers (`ICPConvergenceCriteria(relative_rmse=M,
    /// relative_fitness=M)`); the library's own tolerances off.
    #[arg(long, value_name = "M")]
    open3d_criteria: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn read_xyz(path: &Path) -> anyhow::Result<Vec<Point3>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> = line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}: not numbers: {line:?}", path.display(), i + 1))?;
        if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
            bail!(
                "{}:{}: expected three finite numbers, got {line:?}",
                path.display(),
                i + 1
            );
        }
        out.push(Point3::new(v[0], v[1], v[2]));
    }
    if out.len() < 3 {
        bail!(
            "{}: {} point(s), ICP needs at least 3",
            path.display(),
            out.len()
        );
    }
    Ok(out)
}

fn matrix(x: &Pose3) -> [[f64; 4]; 4] {
    let m = x.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    if let Some(d) = args.max_correspondence
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--max-correspondence must be a positive distance in metres, got {d}");
    }
    let source = read_xyz(&args.source)?;
    let target_pts = read_xyz(&args.target)?;
    let target = PointCloudSurface::new(&target_pts)
        .with_context(|| format!("target {}", args.target.display()))?;
    let config = IcpConfig {
        variant: IcpVariant::Se3,
        iterations: args.iterations,
        max_correspondence_m: args.max_correspondence,
        anderson_depth: args.anderson_depth,
        ..IcpConfig::default()
    };
    if let Some(m) = args.open3d_criteria
        && !(m.is_finite() && m >= 0.0)
    {
        bail!("--open3d-criteria must be a distance >= 0 in metres, got {m}");
    }
    let config = if args.no_early_exit || args.open3d_criteria.is_some() {
        IcpConfig {
            tolerance_translation_m: 0.0,
            tolerance_rotation_rad: 0.0,
            relative_tolerance: 0.0,
            rmse_change_tolerance_m: args.open3d_criteria.unwrap_or(0.0),
            ..config
        }
    } else {
        config
    };
    // Fewer than 3 points within --max-correspondence is the library's NoCorrespondence error.
    let result = register(&source, &target, Pose3::identity(), &config).with_context(|| {
        format!(
            "registering {} onto {} (--max-correspondence {})",
            args.source.display(),
            args.target.display(),
            args.max_correspondence
                .map_or("none".to_owned(), |d| format!("{d} m")),
        )
    })?;
    // Time repeated registrations for at least 0.2 s (at least 5 runs).
    let start = Instant::now();
    let mut runs = 0u32;
    while runs < 5 || start.elapsed().as_secs_f64() < 0.2 {
        std::hint::black_box(register(&source, &target, Pose3::identity(), &config)?);
        runs += 1;
    }
    let us = start.elapsed().as_secs_f64() * 1e6 / f64::from(runs);
    let t = matrix(&result.x_target_source);
    if args.json {
        let out = serde_json::json!({
            "transform": t,
            "rmse_m": result.inlier_rmse_m,
            "iterations": result.iterations,
            "us_per_registration": us,
        });
        outln!("{out}");
    } else {
        outln!("transform (source -> target):");
        for row in t {
            outln!(
                "  {:>12.8} {:>12.8} {:>12.8} {:>12.8}",
                row[0],
                row[1],
                row[2],
                row[3]
            );
        }
        outln!(
            "inlier rmse: {:.6e} m ({} of {} points inliers, {} iterations)",
            result.inlier_rmse_m,
            result.inliers,
            source.len(),
            result.iterations
        );
        outln!("time per registration: {us:.1} us ({runs} runs)");
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
