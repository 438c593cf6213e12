//! `cargo xtask bench`: the control step of `membrane run` timed stage by stage on simulated
//! episodes with the shipped models (the paper's Table of step times, and its scaling in K and
//! T); `--criterion` runs the criterion benches instead.

use anyhow::{Context, bail};
use membrane_control::controller::StageTimes;
use membrane_control::{ControllerConfig, EpisodeOptions, Method, Models, Runner, TaskName};
use membrane_output::outln;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::Command;

/// Arguments of `cargo xtask bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Run the criterion benches (of the workspace, or of `--package`) instead of the control
    /// step.
    #[arg(long)]
    criterion: bool,
    /// With `--criterion`: only this package, e.g. `membrane-mppi`.
    #[arg(long, short, requires = "criterion")]
    package: Option<String>,
    /// The task whose episodes give the states (`drawing` or `pivoting`).
    #[arg(long, default_value = "drawing")]
    task: TaskName,
    /// The method planned with.
    #[arg(long, default_value = "bubble-dynamics")]
    method: String,
    /// A catalogue tool name or a tool URDF file (default: the task's first train tool).
    #[arg(long)]
    tool: Option<String>,
    /// Control steps timed at the configured K and T (at least 100 for the figures).
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// Control steps timed per point of the scaling grid.
    #[arg(long, default_value_t = 30)]
    scaling_steps: usize,
    /// Skip the scaling grid (K in {100, 300, 1000} x T in {2, 5}).
    #[arg(long)]
    no_scaling: bool,
    /// Models directory (default: the shipped `assets/models`).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Controller settings (default: `assets/config/controller.toml`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the first episode (the next episodes count up from it).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the figures as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The paper's step times (RTX 3070, K = 100, T = 2), seconds: dynamics queries, pose
/// estimation, cost, total.
const PAPER_S: [f64; 4] = [4e-5, 0.6, 0.4, 3.0];

/// The scaling grid.
const GRID_K: [usize; 3] = [100, 300, 1000];
const GRID_T: [usize; 2] = [2, 5];

/// Runs the command.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    if args.criterion {
        return criterion(args.package.as_deref());
    }
    if args.steps == 0 || (!args.no_scaling && args.scaling_steps == 0) {
        bail!("--steps and --scaling-steps must be at least 1");
    }
    if let Some(path) = &args.json {
        membrane_output::check_output_file("--json", path)?;
    }
    let method = Method::parse(&args.method)?;
    let spec = args.tool.clone().unwrap_or_else(|| "train".into());
    let tool = membrane_control::tools::resolve_tools(&spec, args.task.tool_kind())?
        .into_iter()
        .next()
        .context("no tool selected")?;
    let config = ControllerConfig::load_or_default(args.config.as_deref())?;
    let dir = args
        .models
        .clone()
        .unwrap_or_else(membrane_control::default_models_dir);
    let threads = rayon::current_num_threads();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let sample = |config: ControllerConfig, steps: usize| -> anyhow::Result<Vec<StageTimes>> {
        let models = Models::load(&dir, args.task, &[method])?;
        let runner = Runner::new(args.task, models, config);
        let mut times = Vec::with_capacity(steps);
        let mut seed = args.seed;
        let mut empty_episodes = 0;
        while times.len() < steps {
            let options = EpisodeOptions {
                seed,
                record: None,
                max_actions: Some(steps - times.len()),
                log_clock: None,
            };
            let before = times.len();
            runner.run(&tool, method, &options, &mut |line| times.push(line.times))?;
            if times.len() == before {
                empty_episodes += 1;
                if empty_episodes >= 5 {
                    bail!(
                        "five episodes of {} ended before their first step",
                        tool.name
                    );
                }
            }
            seed += 1;
        }
        Ok(times)
    };

    outln!(
        "control step of `membrane run --task {} --method {method} --tool {}`: K = {}, T = {}, \
         models {}, {threads} rayon threads on {cpus} CPUs",
        args.task,
        tool.name,
        config.num_samples,
        config.horizon,
        dir.display()
    );
    let steps = sample(config, args.steps)?;
    let stats = Stats::of(&steps);
    outln!("{}", stats.table(steps.len()));

    let mut scaling = Vec::new();
    if !args.no_scaling {
        outln!(
            "\nscaling ({} steps each; time per row = total / (K x T))",
            args.scaling_steps
        );
        outln!(
            "{:>6} {:>3} {:>7} {:>12} {:>12} {:>14}",
            "K",
            "T",
            "K x T",
            "median ms",
            "p95 ms",
            "us per row"
        );
        for &t in &GRID_T {
            for &k in &GRID_K {
                let c = ControllerConfig {
                    num_samples: k,
                    horizon: t,
                    ..config
                };
                let s = Stats::of(&sample(c, args.scaling_steps)?);
                let per_row = s.total.0 / (k * t) as f64;
                outln!(
                    "{k:>6} {t:>3} {:>7} {:>12.2} {:>12.2} {:>14.2}",
                    k * t,
                    s.total.0 * 1e3,
                    s.total.1 * 1e3,
                    per_row * 1e6
                );
                scaling.push(json!({
                    "k": k, "t": t, "total_s": s.total.0, "total_p95_s": s.total.1,
                    "per_row_s": per_row,
                }));
            }
        }
        let per_row: Vec<f64> = scaling
            .iter()
            .filter_map(|v| v["per_row_s"].as_f64())
            .collect();
        let first = per_row.first().copied().unwrap_or(f64::NAN);
        let worst = per_row.iter().copied().fold(f64::NAN, f64::max);
        outln!(
            "largest time per row / time per row at K x T = {}: {:.2} (linear or better at <= 1)",
            GRID_K[0] * GRID_T[0],
            worst / first
        );
    }

    if let Some(path) = &args.json {
        let v = json!({
            "task": args.task.as_str(),
            "method": method.to_string(),
            "tool": tool.name,
            "k": config.num_samples,
            "t": config.horizon,
            "steps": steps.len(),
            "threads": threads,
            "cpus": cpus,
            "dynamics_s": stats.dynamics.0,
            "pose_estimation_s": stats.pose.0,
            "cost_s": stats.cost.0,
            "total_s": stats.total.0,
            "total_p95_s": stats.total.1,
            "stages": stats.json(),
            "paper_s": {
                "dynamics_s": PAPER_S[0], "pose_estimation_s": PAPER_S[1],
                "cost_s": PAPER_S[2], "total_s": PAPER_S[3],
            },
            "scaling": scaling,
        });
        let text = serde_json::to_string_pretty(&v)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}

/// Median and 95th percentile of one stage over the steps, seconds.
type Quantiles = (f64, f64);

/// The quantiles of every stage.
struct Stats {
    encode: Quantiles,
    dynamics: Quantiles,
    decode: Quantiles,
    pose: Quantiles,
    imprint: Quantiles,
    icp: Quantiles,
    projection: Quantiles,
    iterations: Quantiles,
    cost: Quantiles,
    mppi: Quantiles,
    total: Quantiles,
    execute: Quantiles,
}

fn quantiles(steps: &[StageTimes], f: impl Fn(&StageTimes) -> f64) -> Quantiles {
    let mut v: Vec<f64> = steps.iter().map(f).collect();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        if v.is_empty() {
            return f64::NAN;
        }
        // Nearest rank.
        let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        v[i]
    };
    (at(0.5), at(0.95))
}

impl Stats {
    fn of(steps: &[StageTimes]) -> Self {
        Self {
            encode: quantiles(steps, |s| s.encode_s),
            dynamics: quantiles(steps, |s| s.dynamics_s),
            decode: quantiles(steps, |s| s.decode_s),
            pose: quantiles(steps, |s| s.pose_estimation_s),
            imprint: quantiles(steps, |s| s.imprint_cpu_s),
            icp: quantiles(steps, |s| s.icp_cpu_s),
            projection: quantiles(steps, |s| s.projection_cpu_s),
            iterations: quantiles(steps, |s| s.icp_iterations),
            cost: quantiles(steps, |s| s.cost_s),
            mppi: quantiles(steps, |s| s.mppi_s),
            total: quantiles(steps, |s| s.total_s),
            execute: quantiles(steps, |s| s.execute_s),
        }
    }

    /// Label, JSON key and quantiles of every row.
    fn rows(&self) -> [(&'static str, &'static str, Quantiles); 11] {
        [
            ("encode", "encode", self.encode),
            ("dynamics queries", "dynamics", self.dynamics),
            ("decode", "decode", self.decode),
            ("pose estimation", "pose_estimation", self.pose),
            ("  upsample + imprint (CPU)", "imprint_cpu", self.imprint),
            ("  ICP (CPU)", "icp_cpu", self.icp),
            (
                "  contact projection (CPU)",
                "projection_cpu",
                self.projection,
            ),
            ("cost", "cost", self.cost),
            ("MPPI bookkeeping", "mppi", self.mppi),
            ("total", "total", self.total),
            ("(not in the step) act + sense", "execute", self.execute),
        ]
    }

    fn table(&self, n: usize) -> String {
        let mut out = format!(
            "\n{:<32} {:>10} {:>10} {:>14}\n",
            format!("stage ({n} steps)"),
            "median ms",
            "p95 ms",
            "paper s (GPU)"
        );
        let paper = |name: &str| match name {
            "dynamics queries" => format!("{:.0e}", PAPER_S[0]),
            "pose estimation" => format!("{}", PAPER_S[1]),
            "cost" => format!("{}", PAPER_S[2]),
            "total" => format!("{}", PAPER_S[3]),
            _ => "-".into(),
        };
        for (name, _, (m, p)) in self.rows() {
            out.push_str(&format!(
                "{name:<32} {:>10.3} {:>10.3} {:>14}\n",
                m * 1e3,
                p * 1e3,
                paper(name)
            ));
        }
        out.push_str(&format!(
            "ICP iterations per estimate: median {:.1}, p95 {:.1}\n",
            self.iterations.0, self.iterations.1
        ));
        out.push_str(
            "the CPU rows of pose estimation are summed over the threads that ran them (the \
             wall row is their share of the step)",
        );
        out
    }

    fn json(&self) -> Value {
        let mut m = serde_json::Map::new();
        for (_, key, (median, p95)) in self.rows() {
            m.insert(key.into(), json!({"median_s": median, "p95_s": p95}));
        }
        m.insert(
            "icp_iterations".into(),
            json!({"median": self.iterations.0, "p95": self.iterations.1}),
        );
        Value::Object(m)
    }
}

/// Runs `cargo bench` for the workspace or one package.
fn criterion(package: Option<&str>) -> anyhow::Result<()> {
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(crate::project_root()).arg("bench");
    match package {
        Some(p) => cmd.args(["--package", p]),
        None => cmd.arg("--workspace"),
    };
    let status = cmd.status().context("running cargo bench")?;
    if !status.success() {
        bail!("cargo bench failed: {status}");
    }
    Ok(())
}
