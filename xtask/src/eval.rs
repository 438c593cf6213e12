//! `cargo xtask eval-drawing | eval-pivoting`: the evaluation of the paper's Table 1.
//!
//! The work is a list of episodes in canonical order: tool-major, then trial, then method.
//! Each episode's seed derives from the run's seed, the tool's name and the trial only (never
//! the method), so every method meets the same trials (the same line or the same goal angle,
//! the same simulated noise). A shard `I/N` runs every N-th episode of that list; worker
//! threads run episodes in parallel, each with its own runner, and the results are kept in the
//! canonical order, so the output does not depend on the thread count. `cargo xtask merge`
//! joins shard files into the file an unsharded run writes.
//!
//! Outputs in `--out DIR`: `TASK.json` (scores per method and split, per tool, and every
//! episode's detail), `table.md` (the paper's Table 1 with the paper's numbers beside ours,
//! both tasks when both files are there), `TASK-strip.png` (Figs. 7 and 8) and, for drawing,
//! `drawing-overlay-METHOD.png` (Fig. 9). A shard writes `TASK.shard-I-of-N.json` only.

use crate::collect::parse_shard;
use crate::eval_plot;
use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use membrane_control::{ControllerConfig, EpisodeOptions, EpisodeOutcome, Method, Models, Runner};
use membrane_core::math::wrap_angle;
use membrane_scene::catalogue::tool_seed;
use membrane_scene::{Split, ToolModel};
use membrane_tasks::score::BoardMask;
use rand_xoshiro::SplitMix64;
use rand_xoshiro::rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

pub use membrane_tasks::TaskName;

/// Trials per tool whose drawing masks the results keep for the overlay figures (trial 0 of
/// every tool).
pub const OVERLAY_TRIALS: usize = 1;

/// Arguments of `cargo xtask eval-drawing` and `eval-pivoting`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Models directory (default: the shipped `assets/models`).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Comma-separated methods, or `all` (the task's methods of Table 1).
    #[arg(long, default_value = "all")]
    pub methods: String,
    /// Trials per tool.
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// `train`, `test`, catalogue tool names and/or tool URDF files, comma-separated.
    #[arg(long, default_value = "train,test")]
    pub tools: String,
    /// Seed of the run (each episode's seed derives from it, the tool and the trial).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (default `results/eval` under the workspace root).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write an episode MCAP each under `DIR/episodes/`.
    #[arg(long)]
    pub record: bool,
    /// `I/N`: run only shard I (0-based) of N, every N-th episode.
    #[arg(long)]
    pub shard: Option<String>,
    /// Episodes in parallel (default: the available cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Stop every episode after this many actions (default: the task's budget; smoke runs).
    #[arg(long)]
    pub max_actions: Option<usize>,
    /// Controller settings (default: `assets/config/controller.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Drawing: what to draw, a built-in path (`line`, the default and Table 1's; `circle`,
    /// `square`, `wave`) or an SVG file. Another path than the line writes to
    /// `results/eval/path-NAME` unless `--out` says.
    #[arg(long)]
    pub path: Option<String>,
    /// Drawing with an SVG `--path`: the centre of the drawing on the board, `X,Y` in metres
    /// (default the board's centre).
    #[arg(long)]
    pub path_origin: Option<String>,
    /// Drawing with an SVG `--path`: the longer side of the drawing on the board, metres
    /// (default: the SVG's units as millimetres).
    #[arg(long)]
    pub path_size: Option<f64>,
}

impl EvalArgs {
    /// The defaults of the command line, writing to `out`.
    pub fn new(out: PathBuf) -> Self {
        Self {
            models: None,
            methods: "all".into(),
            trials: 10,
            tools: "train,test".into(),
            seed: 0,
            out: Some(out),
            record: false,
            shard: None,
            threads: None,
            max_actions: None,
            config: None,
            quiet: false,
            path: None,
            path_origin: None,
            path_size: None,
        }
    }
}

/// A tool of the run and its split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolEntry {
    /// The tool's name.
    pub name: String,
    /// `train` or `test`.
    pub split: String,
}

/// Mean, standard deviation (population) and the values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population, as the paper's numpy).
    pub std: f64,
    /// The values, in tool then trial order.
    pub scores: Vec<f64>,
}

impl Stats {
    /// The statistics of `scores` (NaN mean and std when empty).
    pub fn of(scores: Vec<f64>) -> Self {
        let n = scores.len() as f64;
        let mean = scores.iter().sum::<f64>() / n;
        let var = scores.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n;
        Self {
            mean,
            std: var.sqrt(),
            scores,
        }
    }
}

/// The results of one method on one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitStats {
    /// Mean score.
    pub mean: f64,
    /// Standard deviation of the scores.
    pub std: f64,
    /// Every trial's score.
    pub scores: Vec<f64>,
    /// The same per tool.
    pub per_tool: BTreeMap<String, Stats>,
    /// Drawing: the precision of the ink beside the coverage score.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<Stats>,
}

/// The pivoting detail of an episode, degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PivotingDetail {
    /// Goal angle.
    pub goal_deg: f64,
    /// Estimated angle when the pivoting actions began.
    pub start_deg: f64,
    /// The last stable estimated angle (what the score compares with the goal).
    pub achieved_deg: f64,
    /// The true in-hand angle at the end.
    pub true_deg: Option<f64>,
}

/// A board mask, run-length encoded: `[first, count]` runs of set pixels, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskRuns {
    /// Columns.
    pub width_px: usize,
    /// Rows.
    pub height_px: usize,
    /// Pixel size, metres.
    pub resolution_m: f64,
    /// Runs of set pixels.
    pub runs: Vec<[usize; 2]>,
}

impl MaskRuns {
    /// Encodes `mask`.
    pub fn encode(mask: &BoardMask) -> Self {
        let mut runs: Vec<[usize; 2]> = Vec::new();
        for (i, set) in mask.data.iter().enumerate() {
            if !*set {
                continue;
            }
            match runs.last_mut() {
                Some(r) if r[0] + r[1] == i => r[1] += 1,
                _ => runs.push([i, 1]),
            }
        }
        Self {
            width_px: mask.width_px,
            height_px: mask.height_px,
            resolution_m: mask.resolution_m,
            runs,
        }
    }

    /// The board coordinates (x, y) of every set pixel's centre, metres.
    pub fn pixel_centres_m(&self) -> Vec<[f64; 2]> {
        let r = self.resolution_m;
        let (hw, hh) = (
            0.5 * self.width_px as f64 * r,
            0.5 * self.height_px as f64 * r,
        );
        let mut out = Vec::new();
        for &[first, count] in &self.runs {
            for i in first..first + count {
                let (col, row) = (i % self.width_px.max(1), i / self.width_px.max(1));
                out.push([(col as f64 + 0.5) * r - hw, (row as f64 + 0.5) * r - hh]);
            }
        }
        out
    }
}

/// The drawing detail of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrawingDetail {
    /// The desired path's name (`line`, a built-in's, an SVG file's).
    #[serde(default)]
    pub path: String,
    /// The true marker tip on the board after each step (board x, y), metres.
    pub tip_board_m: Vec<[f64; 2]>,
    /// The desired mask (kept for the overlay trials only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub desired: Option<MaskRuns>,
    /// The ink at the end (kept for the overlay trials only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ink: Option<MaskRuns>,
}

/// One episode of the evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Position in the run's canonical episode order.
    pub ordinal: usize,
    /// The tool.
    pub tool: String,
    /// Its split.
    pub split: String,
    /// The trial of the tool, from 0.
    pub trial: usize,
    /// The method.
    pub method: String,
    /// The episode's seed.
    pub seed: u64,
    /// The score (drawing coverage, pivoting error in degrees).
    pub score: f64,
    /// Drawing: the ink's precision.
    pub precision: Option<f64>,
    /// Why the episode ended.
    pub end: String,
    /// Actions executed.
    pub actions: usize,
    /// Actions the simulated world rejected.
    pub failed_actions: usize,
    /// Actions the robot stopped at its wrist force limit (`RobotLimits::max_wrist_force_n`).
    #[serde(default)]
    pub force_limited_actions: usize,
    /// The largest wrist force the robot saw during the actions (the norm after the bias), N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_wrist_force_n: Option<f64>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Pivoting detail.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pivoting: Option<PivotingDetail>,
    /// Drawing detail.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drawing: Option<DrawingDetail>,
}

/// The results file, `TASK.json` (or a shard's `TASK.shard-I-of-N.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalFile {
    /// `drawing` or `pivoting`.
    pub task: String,
    /// Per method, per split (`train`, `test`) the scores.
    pub methods: BTreeMap<String, BTreeMap<String, SplitStats>>,
    /// The methods in the order of Table 1.
    pub method_order: Vec<String>,
    /// The tools, in run order.
    pub tools: Vec<ToolEntry>,
    /// Trials per tool.
    pub trials_per_tool: usize,
    /// Seed of the run.
    pub seed: u64,
    /// Wall time, seconds (a merged file: the sum over its shards).
    pub wall_s: f64,
    /// The models directory.
    pub models: String,
    /// The per-episode action limit, if any.
    pub max_actions: Option<usize>,
    /// Drawing: the path drawn (`line`: the evaluation line of Table 1).
    #[serde(default = "line_path_name")]
    pub path: String,
    /// `I/N` for a shard file; absent for a complete run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<String>,
    /// Every episode, in canonical order.
    pub episodes: Vec<EpisodeRecord>,
}

fn line_path_name() -> String {
    "line".into()
}

/// One planned episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Planned {
    /// Position in canonical order.
    pub ordinal: usize,
    /// Index into the tool list.
    pub tool: usize,
    /// Trial of the tool.
    pub trial: usize,
    /// The method.
    pub method: Method,
}

/// The canonical episode order: tool-major, then trial, then method.
pub fn plan(tools: usize, trials: usize, methods: &[Method]) -> Vec<Planned> {
    let mut out = Vec::with_capacity(tools * trials * methods.len());
    for tool in 0..tools {
        for trial in 0..trials {
            for &method in methods {
                out.push(Planned {
                    ordinal: out.len(),
                    tool,
                    trial,
                    method,
                });
            }
        }
    }
    out
}

/// The seed of trial `trial` of the tool named `tool` in a run seeded `seed` (the same for
/// every method).
pub fn episode_seed(seed: u64, tool: &str, trial: usize) -> u64 {
    // Output `trial` (from 0) of a SplitMix64 seeded with the name hash.
    let mut rng = SplitMix64::seed_from_u64(tool_seed(seed, tool));
    for _ in 0..trial {
        rng.next_u64();
    }
    rng.next_u64()
}

fn split_name(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::Test => "test",
    }
}

/// The file name of a task's results (`TASK.json`, or a shard's `TASK.shard-I-of-N.json`).
pub fn results_name(task: TaskName, shard: Option<(usize, usize)>) -> String {
    match shard {
        None => format!("{task}.json"),
        Some((i, n)) => format!("{task}.shard-{i}-of-{n}.json"),
    }
}

fn record_of(
    p: &Planned,
    tool: &ToolModel,
    outcome: &EpisodeOutcome,
    keep_masks: bool,
) -> Result<EpisodeRecord> {
    if !outcome.score.is_finite() {
        bail!(
            "episode {} ({} trial {} by {}): the score is {} (not a number)",
            p.ordinal,
            tool.name,
            p.trial,
            p.method,
            outcome.score
        );
    }
    let pivoting = outcome.pivoting.map(|t| PivotingDetail {
        goal_deg: t.goal_rad.to_degrees(),
        start_deg: t.start_rad.to_degrees(),
        achieved_deg: t.achieved_rad.to_degrees(),
        true_deg: t.true_rad.map(f64::to_degrees),
    });
    let drawing = outcome.drawing.as_ref().map(|d| DrawingDetail {
        path: d.path.name.clone(),
        tip_board_m: d.tip_board_m.clone(),
        desired: keep_masks.then(|| MaskRuns::encode(&d.desired)),
        ink: keep_masks.then(|| MaskRuns::encode(&d.ink)),
    });
    Ok(EpisodeRecord {
        ordinal: p.ordinal,
        tool: tool.name.clone(),
        split: split_name(tool.split).into(),
        trial: p.trial,
        method: p.method.name().into(),
        seed: outcome.seed,
        score: outcome.score,
        precision: outcome.precision.filter(|v| v.is_finite()),
        end: outcome.end.into(),
        actions: outcome.actions,
        failed_actions: outcome.failed_actions,
        force_limited_actions: outcome.steps.iter().filter(|l| l.force_limited).count(),
        peak_wrist_force_n: outcome
            .steps
            .iter()
            .filter_map(|l| l.peak_wrist_force_n)
            .reduce(f64::max),
        wall_s: outcome.wall_s,
        pivoting,
        drawing,
    })
}

/// The per-method, per-split statistics of `episodes`.
pub fn aggregate(
    episodes: &[EpisodeRecord],
    method_order: &[String],
    tools: &[ToolEntry],
    drawing: bool,
) -> BTreeMap<String, BTreeMap<String, SplitStats>> {
    let mut out = BTreeMap::new();
    for m in method_order {
        let mut splits = BTreeMap::new();
        for split in ["train", "test"] {
            let of_split: Vec<&EpisodeRecord> = episodes
                .iter()
                .filter(|e| &e.method == m && e.split == split)
                .collect();
            if of_split.is_empty() {
                continue;
            }
            let all = Stats::of(of_split.iter().map(|e| e.score).collect());
            let mut per_tool = BTreeMap::new();
            for t in tools.iter().filter(|t| t.split == split) {
                let s: Vec<f64> = of_split
                    .iter()
                    .filter(|e| e.tool == t.name)
                    .map(|e| e.score)
                    .collect();
                if !s.is_empty() {
                    per_tool.insert(t.name.clone(), Stats::of(s));
                }
            }
            let precision = drawing.then(|| {
                Stats::of(
                    of_split
                        .iter()
                        .map(|e| e.precision.unwrap_or(f64::NAN))
                        .collect(),
                )
            });
            splits.insert(
                split.to_string(),
                SplitStats {
                    mean: all.mean,
                    std: all.std,
                    scores: all.scores,
                    per_tool,
                    precision,
                },
            );
        }
        out.insert(m.clone(), splits);
    }
    out
}

/// Runs the evaluation of `task`; returns the results file it wrote.
pub fn run(task: TaskName, args: &EvalArgs) -> Result<PathBuf> {
    let started = Instant::now();
    if args.trials == 0 {
        bail!("--trials must be at least 1");
    }
    if args.threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let methods = Method::parse_list(&args.methods, task).context("--methods")?;
    if let Some(m) = methods.iter().find(|m| !Method::defaults(task).contains(m)) {
        bail!(
            "--methods: {m} is not a method of {task} (the methods are {})",
            Method::defaults(task)
                .iter()
                .map(|m| m.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let tools = membrane_control::tools::resolve_tools(&args.tools, task.tool_kind())?;
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let (si, sn) = shard.unwrap_or((0, 1));
    let models_dir = args
        .models
        .clone()
        .unwrap_or_else(membrane_control::default_models_dir);
    let config = ControllerConfig::load_or_default(args.config.as_deref())?;
    let path = match (&args.path, task) {
        (Some(spec), TaskName::Drawing) => Some(membrane_control::tools::resolve_path(
            spec,
            args.path_origin.as_deref(),
            args.path_size,
        )?),
        (Some(_), TaskName::Pivoting) => bail!("--path is for eval-drawing"),
        (None, _) if args.path_origin.is_some() || args.path_size.is_some() => {
            bail!("--path-origin and --path-size place a --path SVG file; no --path given")
        }
        (None, _) => None,
    };
    if let Some(p) = &path {
        // Every marker must be able to draw it: an error names the element before any episode.
        let drawing = membrane_tasks::drawing::DrawingTask::load_default()?;
        for tool in &tools {
            drawing
                .check_path(p, tool)
                .with_context(|| format!("--path {} with {}", p.name, tool.name))?;
        }
    }
    let path_name = path
        .as_ref()
        .map_or_else(line_path_name, |p| p.name.clone());
    // Load once up front so that a missing model fails before any episode runs.
    let first_models = Models::load(&models_dir, task, &methods)?;
    let out = args.out.clone().unwrap_or_else(|| {
        let eval = crate::project_root().join("results").join("eval");
        match &path {
            Some(p) if p.name != "line" => eval.join(format!("path-{}", file_stem(&p.name))),
            _ => eval,
        }
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let episodes_dir = out.join("episodes");
    if args.record {
        std::fs::create_dir_all(&episodes_dir)
            .with_context(|| format!("creating {}", episodes_dir.display()))?;
    }

    let all = plan(tools.len(), args.trials, &methods);
    let mine: Vec<Planned> = all.into_iter().filter(|p| p.ordinal % sn == si).collect();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, mine.len().max(1));

    let pb = ProgressBar::new(mine.len() as u64);
    if args.quiet {
        pb.set_draw_target(ProgressDrawTarget::hidden());
    }
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} episodes (eta {eta}) {msg}",
        )
        .map_err(|e| anyhow!("progress style: {e}"))?,
    );
    pb.set_prefix(format!("eval-{task}"));

    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let results: Mutex<Vec<Option<EpisodeRecord>>> = Mutex::new(vec![None; mine.len()]);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let first_models = Mutex::new(Some(first_models));
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                let worker = || -> Result<()> {
                    let models = match first_models.lock().ok().and_then(|mut m| m.take()) {
                        Some(m) => m,
                        None => Models::load(&models_dir, task, &methods)?,
                    };
                    let runner = match &path {
                        Some(p) => Runner::new(task, models, config).with_path(p.clone())?,
                        None => Runner::new(task, models, config),
                    };
                    loop {
                        if stop.load(Ordering::Relaxed) {
                            return Ok(());
                        }
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(p) = mine.get(k) else {
                            return Ok(());
                        };
                        let tool = &tools[p.tool];
                        let seed = episode_seed(args.seed, &tool.name, p.trial);
                        let record = args.record.then(|| {
                            episodes_dir.join(format!(
                                "{task}-{}-{}-t{}.mcap",
                                p.method, tool.name, p.trial
                            ))
                        });
                        let options = EpisodeOptions {
                            seed,
                            record,
                            max_actions: args.max_actions,
                            log_clock: None,
                        };
                        let outcome = runner
                            .run(tool, p.method, &options, &mut |_| {})
                            .with_context(|| {
                                format!(
                                    "{task} episode {}: {} trial {} by {} (seed {seed})",
                                    p.ordinal, tool.name, p.trial, p.method
                                )
                            })?;
                        let rec = record_of(p, tool, &outcome, p.trial < OVERLAY_TRIALS)?;
                        pb.set_message(format!(
                            "{} {} t{}: {:.3}",
                            p.method, tool.name, p.trial, rec.score
                        ));
                        pb.inc(1);
                        results
                            .lock()
                            .map_err(|_| anyhow!("results lock poisoned"))?[k] = Some(rec);
                    }
                };
                if let Err(e) = worker() {
                    stop.store(true, Ordering::Relaxed);
                    if let Ok(mut slot) = first_error.lock()
                        && slot.is_none()
                    {
                        *slot = Some(e);
                    }
                }
            });
        }
    });
    pb.finish_and_clear();
    if let Some(e) = first_error
        .into_inner()
        .map_err(|_| anyhow!("error lock poisoned"))?
    {
        return Err(e);
    }
    let episodes: Vec<EpisodeRecord> = results
        .into_inner()
        .map_err(|_| anyhow!("results lock poisoned"))?
        .into_iter()
        .collect::<Option<_>>()
        .context("an episode produced no result")?;
    let tool_entries: Vec<ToolEntry> = tools
        .iter()
        .map(|t| ToolEntry {
            name: t.name.clone(),
            split: split_name(t.split).into(),
        })
        .collect();
    let method_order: Vec<String> = methods.iter().map(|m| m.name().to_string()).collect();
    let file = EvalFile {
        task: task.as_str().into(),
        methods: aggregate(
            &episodes,
            &method_order,
            &tool_entries,
            task == TaskName::Drawing,
        ),
        method_order,
        tools: tool_entries,
        trials_per_tool: args.trials,
        seed: args.seed,
        wall_s: started.elapsed().as_secs_f64(),
        models: models_dir.display().to_string(),
        max_actions: args.max_actions,
        path: path_name,
        shard: shard.map(|(i, n)| format!("{i}/{n}")),
        episodes,
    };
    let path = out.join(results_name(task, shard));
    write_json(&path, &file)?;
    if shard.is_none() {
        write_reports(&out, &file)?;
    }
    eprintln!(
        "{task}: {} episodes in {:.1} s ({threads} threads); wrote {}",
        file.episodes.len(),
        file.wall_s,
        path.display()
    );
    Ok(path)
}

/// A path's name as a file name part: an SVG file's stem, a built-in's name.
fn file_stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_owned(), |s| s.to_string_lossy().into_owned())
}

fn write_json(path: &Path, file: &EvalFile) -> Result<()> {
    let text = serde_json::to_string_pretty(file)? + "\n";
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Reads a results file.
pub fn read_file(path: &Path) -> Result<EvalFile> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not an evaluation results file", path.display()))
}

/// Writes the table (both tasks when both files are in `out`) and `file`'s figures.
pub fn write_reports(out: &Path, file: &EvalFile) -> Result<()> {
    let table = table_markdown(out)?;
    let path = out.join("table.md");
    std::fs::write(&path, &table).with_context(|| format!("writing {}", path.display()))?;
    eval_plot::strip_plot(&out.join(format!("{}-strip.png", file.task)), file)?;
    if file.task == "drawing" {
        for m in &file.method_order {
            eval_plot::overlay_plot(&out.join(format!("drawing-overlay-{m}.png")), file, m)?;
        }
    }
    Ok(())
}

/// The paper's Table 1: (train mean, train std, test mean, test std) of a method on a task.
pub fn paper_numbers(task: &str, method: &str) -> Option<[f64; 4]> {
    Some(match (task, method) {
        ("drawing", "bubble-dynamics") => [0.674, 0.235, 0.707, 0.188],
        ("drawing", "linear") => [0.574, 0.328, 0.633, 0.206],
        ("drawing", "object-pose") => [0.348, 0.225, 0.449, 0.244],
        ("drawing", "fixed") => [0.402, 0.239, 0.361, 0.159],
        ("drawing", "pseudo-random") => [0.114, 0.107, 0.050, 0.040],
        ("pivoting", "bubble-dynamics") => [6.96, 12.2, 5.41, 6.33],
        ("pivoting", "linear") => [14.4, 19.8, 11.5, 12.8],
        ("pivoting", "object-pose") => [24.2, 38.9, 16.8, 26.9],
        ("pivoting", "jacobian") => [22.8, 36.7, 9.39, 20.5],
        ("pivoting", "pseudo-random") => [16.9, 16.9, 24.6, 37.4],
        _ => return None,
    })
}

/// `table.md` from the results files in `dir` (a half per task whose `TASK.json` is there).
pub fn table_markdown(dir: &Path) -> Result<String> {
    let mut text = String::from(
        "# Table 1: controller performance, ours (simulation) beside the paper's (real robot)\n\n\
         Mean ± standard deviation over every trial of the split's tools.\n",
    );
    let mut any = false;
    for (task, what, decimals) in [
        ("drawing", "coverage, higher is better", 3usize),
        ("pivoting", "angle error (deg), lower is better", 2),
    ] {
        let path = dir.join(format!("{task}.json"));
        if !path.is_file() {
            continue;
        }
        any = true;
        let file = read_file(&path)?;
        let what = if task == "drawing" {
            format!("{} {what}", file.path)
        } else {
            what.to_owned()
        };
        let fmt = |s: Option<&SplitStats>| {
            s.map_or("–".to_string(), |s| {
                format!("{:.d$} ± {:.d$}", s.mean, s.std, d = decimals)
            })
        };
        let paper = |v: Option<[f64; 4]>, i: usize| {
            v.map_or("–".to_string(), |v| {
                format!("{:.d$} ± {:.d$}", v[i], v[i + 1], d = decimals)
            })
        };
        let train_tools = file.tools.iter().filter(|t| t.split == "train").count();
        let test_tools = file.tools.len() - train_tools;
        text.push_str(&format!(
            "\n## {} ({what})\n\n{} trials per tool, {train_tools} train and {test_tools} test tools, seed {}, {:.0} s.\n\n",
            capitalise(task),
            file.trials_per_tool,
            file.seed,
            file.wall_s
        ));
        let drawing = task == "drawing";
        // Pivoting by the simulator's truth as well: the true final in-hand angle against the
        // goal, where every episode of the file has one (a simulated run).
        let truth = !drawing
            && !file.episodes.is_empty()
            && file
                .episodes
                .iter()
                .all(|e| e.pivoting.as_ref().is_some_and(|p| p.true_deg.is_some()));
        let true_error = |method: &str, split: &str| {
            let errors: Vec<f64> = file
                .episodes
                .iter()
                .filter(|e| e.method == method && e.split == split)
                .filter_map(|e| {
                    let p = e.pivoting.as_ref()?;
                    let wrapped = wrap_angle((p.true_deg? - p.goal_deg).to_radians());
                    Some(wrapped.to_degrees().abs())
                })
                .collect();
            if errors.is_empty() {
                "–".to_string()
            } else {
                let s = Stats::of(errors);
                format!("{:.d$} ± {:.d$}", s.mean, s.std, d = decimals)
            }
        };
        if drawing {
            text.push_str("| Method | Train (ours) | Train (paper) | Test (ours) | Test (paper) | Precision train / test (ours) |\n|---|---|---|---|---|---|\n");
        } else if truth {
            text.push_str("| Method | Train (ours) | Train, true (ours) | Train (paper) | Test (ours) | Test, true (ours) | Test (paper) |\n|---|---|---|---|---|---|---|\n");
        } else {
            text.push_str("| Method | Train (ours) | Train (paper) | Test (ours) | Test (paper) |\n|---|---|---|---|---|\n");
        }
        for m in &file.method_order {
            let label = Method::parse(m).map_or(m.clone(), |m| m.paper_label().to_string());
            let splits = file.methods.get(m);
            let train = splits.and_then(|s| s.get("train"));
            let test = splits.and_then(|s| s.get("test"));
            // The paper evaluated the line only.
            let p = paper_numbers(task, m).filter(|_| !drawing || file.path == "line");
            let mut cells = vec![fmt(train)];
            if truth {
                cells.push(true_error(m, "train"));
            }
            cells.extend([paper(p, 0), fmt(test)]);
            if truth {
                cells.push(true_error(m, "test"));
            }
            cells.push(paper(p, 2));
            text.push_str(&format!("| {label} | {} |", cells.join(" | ")));
            if drawing {
                let prec = |s: Option<&SplitStats>| {
                    s.and_then(|s| s.precision.as_ref())
                        .map_or("–".into(), |p| format!("{:.3}", p.mean))
                };
                text.push_str(&format!(" {} / {} |", prec(train), prec(test)));
            }
            text.push('\n');
        }
    }
    if !any {
        bail!(
            "{}: holds neither drawing.json nor pivoting.json",
            dir.display()
        );
    }
    Ok(text)
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// Joins evaluation shard files into the file of an unsharded run in `out` (with the table
/// and figures); returns its path.
pub fn merge(out: &Path, inputs: &[PathBuf]) -> Result<PathBuf> {
    if inputs.is_empty() {
        bail!("merge needs at least one input file");
    }
    let files: Vec<EvalFile> = inputs.iter().map(|p| read_file(p)).collect::<Result<_>>()?;
    let first = &files[0];
    let mut shards_seen: Vec<(usize, usize)> = Vec::new();
    for (f, p) in files.iter().zip(inputs) {
        let same = f.task == first.task
            && f.method_order == first.method_order
            && f.tools == first.tools
            && f.trials_per_tool == first.trials_per_tool
            && f.seed == first.seed
            && f.max_actions == first.max_actions
            && f.path == first.path;
        if !same {
            bail!(
                "{}: a different run from {} (task, methods, tools, trials, seed, max actions and path must agree)",
                p.display(),
                inputs[0].display()
            );
        }
        let s = f
            .shard
            .as_deref()
            .map(parse_shard)
            .transpose()
            .with_context(|| format!("{}: shard field", p.display()))?
            .with_context(|| format!("{}: not a shard (a complete run)", p.display()))?;
        if shards_seen.contains(&s) {
            bail!("{}: shard {}/{} given twice", p.display(), s.0, s.1);
        }
        if shards_seen.first().is_some_and(|f| f.1 != s.1) {
            bail!(
                "{}: shard {}/{} of a run in {} shards",
                p.display(),
                s.0,
                s.1,
                shards_seen[0].1
            );
        }
        shards_seen.push(s);
    }
    let expected = first.tools.len() * first.trials_per_tool * first.method_order.len();
    let mut episodes: Vec<EpisodeRecord> = files.iter().flat_map(|f| f.episodes.clone()).collect();
    episodes.sort_by_key(|e| e.ordinal);
    for w in episodes.windows(2) {
        if w[0].ordinal == w[1].ordinal {
            bail!("episode {} appears in more than one input", w[0].ordinal);
        }
    }
    if episodes.len() != expected {
        let n = shards_seen[0].1;
        let missing: Vec<String> = (0..n)
            .filter(|i| !shards_seen.iter().any(|s| s.0 == *i))
            .map(|i| format!("{i}/{n}"))
            .collect();
        bail!(
            "the inputs hold {} of the run's {expected} episodes (missing shards: {})",
            episodes.len(),
            if missing.is_empty() {
                "none; a shard file is incomplete".into()
            } else {
                missing.join(", ")
            }
        );
    }
    let task: TaskName = first
        .task
        .parse()
        .with_context(|| format!("{}: unknown task {:?}", inputs[0].display(), first.task))?;
    let merged = EvalFile {
        task: first.task.clone(),
        methods: aggregate(
            &episodes,
            &first.method_order,
            &first.tools,
            task == TaskName::Drawing,
        ),
        method_order: first.method_order.clone(),
        tools: first.tools.clone(),
        trials_per_tool: first.trials_per_tool,
        seed: first.seed,
        wall_s: files.iter().map(|f| f.wall_s).sum(),
        models: first.models.clone(),
        max_actions: first.max_actions,
        path: first.path.clone(),
        shard: None,
        episodes,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join(results_name(task, None));
    if inputs.iter().any(|p| p == &path) {
        bail!("{}: the output cannot also be an input", path.display());
    }
    write_json(&path, &merged)?;
    write_reports(out, &merged)?;
    eprintln!(
        "{}: {} episodes from {} shards",
        path.display(),
        merged.episodes.len(),
        inputs.len()
    );
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_ignore_the_method_and_differ_between_trials_and_tools() {
        let a = episode_seed(3, "wrench", 0);
        assert_eq!(a, episode_seed(3, "wrench", 0));
        assert_ne!(a, episode_seed(3, "wrench", 1));
        assert_ne!(a, episode_seed(3, "brush", 0));
        assert_ne!(a, episode_seed(4, "wrench", 0));
        let p = plan(2, 3, &[Method::Fixed, Method::PseudoRandom]);
        assert_eq!(p.len(), 12);
        assert!(p.iter().enumerate().all(|(i, e)| e.ordinal == i));
        assert_eq!(
            (p[5].tool, p[5].trial, p[5].method),
            (0, 2, Method::PseudoRandom)
        );
    }

    #[test]
    fn stats_are_population_and_masks_round_trip() {
        let s = Stats::of(vec![1.0, 3.0]);
        assert_eq!((s.mean, s.std), (2.0, 1.0));
        let mut m = BoardMask::empty([0.01, 0.005], 0.001).unwrap();
        m.stroke([-0.003, 0.0], [0.003, 0.0], 0.002);
        let runs = MaskRuns::encode(&m);
        assert_eq!(runs.pixel_centres_m().len(), m.count());
        let set: Vec<[f64; 2]> = (0..m.height_px)
            .flat_map(|r| (0..m.width_px).map(move |c| (c, r)))
            .filter(|(c, r)| m.data[r * m.width_px + c])
            .map(|(c, r)| m.pixel_centre_m(c, r))
            .collect();
        assert_eq!(runs.pixel_centres_m(), set);
    }

    #[test]
    fn the_paper_numbers_cover_every_default_method() {
        for task in [TaskName::Drawing, TaskName::Pivoting] {
            for m in Method::defaults(task) {
                assert!(
                    paper_numbers(task.as_str(), m.name()).is_some(),
                    "{task} {m}"
                );
            }
        }
    }
}
