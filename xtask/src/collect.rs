//! `cargo xtask collect`: training data for the membrane dynamics, in the simulator or on a
//! robot over ROS 2.
//!
//! The work is a list of blocks (a fixed number of samples of one tool, see
//! `membrane_tasks::collect`); a shard takes every N-th block, worker threads run blocks in
//! parallel on fresh seeded worlds, and one writer appends finished blocks to the MCAP file in
//! their canonical order. `--resume` keeps every complete sample of an interrupted file and
//! regenerates the rest, skipping what is already there. `FILE.summary.json` is computed from
//! the finished file.
//!
//! `--backend ros2` runs the same policies through the same `SensorRig` over the live ROS 2
//! backend ([`membrane_app::ros2_rig`] in its collect mode), one block after the other, each
//! written when it is complete. Against `membrane ros2 sim-bridge --task T` each block starts
//! on a fresh world of the block's seed (the bridge's `new_world` feeder request) and the
//! bridge's feeder feeds the tools, so the file is the one of `--backend sim` but for
//! the states' host stamps; on a live robot the operator feeds each tool at the terminal's
//! prompts, a block starts once the sensors see the tool held, and the file has no ground
//! truth. A robot hold (stale input), a command the robot's limits changed or the force limit
//! ends the sequence unrecorded; Ctrl-C or a stream down ends the run with the robot holding,
//! the unfinished block unrecorded, and `--resume` starts again at that block.

mod ros2;

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use membrane_app::connect::{Backend, ConnectArgs};
use membrane_core::math::pose_to_vector6;
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{GripperModel, Split, ToolKind, ToolModel};
use membrane_sensors::record::dataset::{
    self, ActionMsg, BlockEndMsg, BlockMsg, DatasetWriter, GroundTruthMsg, HiddenMsg, LabelMsg,
    StateMsg, TransitionMsg,
};
use membrane_sensors::record::schema::Time;
use membrane_sensors::record::{McapReader, RecordedMessage, RecorderOptions};
use membrane_tasks::collect::{BlockOutcome, Sample, StateRecord, block_seed, collect_block};
use membrane_tasks::rig::Label;
use membrane_tasks::{AnyTask, TaskName};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Instant;

/// Arguments of `cargo xtask collect`.
#[derive(Debug, Clone, clap::Args)]
pub struct CollectArgs {
    /// The task: `drawing` or `pivoting`.
    #[arg(long)]
    pub task: TaskName,
    /// Total samples (default: the task's samples_per_tool times the number of tools).
    #[arg(long)]
    pub samples: Option<usize>,
    /// `train`, `test`, `augment` (the procedural pivoting tools of `assets/urdf/augment/`), or a
    /// comma-separated list of tool names and/or tool URDF files.
    #[arg(long, default_value = "train")]
    pub tools: String,
    /// Output file (default `out/collect/TASK.mcap` under the workspace root).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the run (every block's seed derives from it, the tool and the block).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// `I/N`: collect only shard I (0-based) of N, every N-th block.
    #[arg(long)]
    pub shard: Option<String>,
    /// Continue an interrupted run in the same file.
    #[arg(long)]
    pub resume: bool,
    /// Samples per block (default: the task config's block_samples).
    #[arg(long)]
    pub block_samples: Option<usize>,
    /// Worker threads (default: the available cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// The backend: `sim` (the simulated world) or `ros2` (a robot over ROS 2, or `membrane
    /// ros2 sim-bridge --task T --tool TOOLS`; docs/ros2.md).
    #[arg(long, value_enum, default_value = "sim")]
    pub backend: Backend,
    /// The largest force the wrist may measure after its bias, N: the simulated robot's wrist
    /// force limit (a step it stops is not recorded), and over ROS 2 the collection's own
    /// (above it the robot holds and the sequence ends unrecorded).
    #[arg(long, default_value_t = 40.0)]
    pub max_force_n: f64,
    /// Drawing: the path of the evaluation share (`collect.evaluation_line_fraction`) instead
    /// of the evaluation line: a built-in (`line`, `circle`, `square`, `wave`) or an SVG file
    /// (random lines stay random).
    #[arg(long)]
    pub path: Option<String>,
    /// Drawing with an SVG `--path`: the centre of the drawing on the board, `X,Y` in metres.
    #[arg(long)]
    pub path_origin: Option<String>,
    /// Drawing with an SVG `--path`: the longer side of the drawing on the board, metres
    /// (default: the SVG's units as millimetres).
    #[arg(long)]
    pub path_size: Option<f64>,
    /// `--backend ros2`: the Zenoh session and the backend's TOML (as `membrane run`).
    #[command(flatten)]
    pub ros2: ConnectArgs,
}

/// One block of the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockPlan {
    /// Position in the run's canonical block order.
    pub ordinal: usize,
    /// Index into the tool list.
    pub tool: usize,
    /// Block index within the tool.
    pub block: usize,
    /// Run-wide index of its first sample.
    pub first_index: u64,
    /// Samples.
    pub samples: usize,
    /// Seed.
    pub seed: u64,
}

/// Parses `I/N`.
pub fn parse_shard(text: &str) -> Result<(usize, usize)> {
    let (i, n) = text
        .split_once('/')
        .ok_or_else(|| anyhow!("--shard {text:?}: expected I/N, e.g. 0/4"))?;
    let i: usize = i
        .trim()
        .parse()
        .with_context(|| format!("--shard {text:?}: I is not a number"))?;
    let n: usize = n
        .trim()
        .parse()
        .with_context(|| format!("--shard {text:?}: N is not a number"))?;
    if n == 0 || i >= n {
        bail!("--shard {text:?}: need 0 <= I < N");
    }
    Ok((i, n))
}

/// Resolves `--tools` for a task: `train`, `test`, names from the catalogue, URDF files.
pub fn resolve_tools(spec: &str, task: TaskName) -> Result<Vec<ToolModel>> {
    Ok(membrane_control::tools::resolve_tools(
        spec,
        task.tool_kind(),
    )?)
}

/// The canonical block list of a run.
pub fn plan(
    n_tools: usize,
    samples: usize,
    block_samples: usize,
    tool_names: &[&str],
    seed: u64,
) -> Vec<BlockPlan> {
    let mut out = Vec::new();
    let mut index = 0u64;
    for (t, name) in tool_names.iter().enumerate().take(n_tools) {
        let n = samples / n_tools + usize::from(t < samples % n_tools);
        let mut done = 0;
        let mut block = 0;
        while done < n {
            let k = block_samples.min(n - done);
            out.push(BlockPlan {
                ordinal: out.len(),
                tool: t,
                block,
                first_index: index,
                samples: k,
                seed: block_seed(seed, name, block),
            });
            index += k as u64;
            done += k;
            block += 1;
        }
    }
    out
}

use membrane_control::sim_rig::{SimLabeller, SimRig};

/// The observation model of tool `index` from `cache`, built on first use.
pub(crate) fn observer_for<'a>(
    cache: &'a mut HashMap<usize, ObservationModel>,
    index: usize,
    tool: &ToolModel,
    gripper: &GripperModel,
    settings: &ObservationSettings,
) -> Result<&'a ObservationModel> {
    Ok(match cache.entry(index) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            e.insert(ObservationModel::with_nominal_rest(
                tool,
                gripper.clone(),
                settings.config_for(&tool.name),
            )?)
        }
    })
}

fn build_rig(
    tasks: &AnyTask,
    gripper: &GripperModel,
    seed: u64,
    max_force_n: f64,
) -> Result<(SimRig, SimLabeller)> {
    let (rig, labeller, _oracle) = membrane_control::sim_rig::build_rig_with(
        tasks.surface(),
        tasks.action_bounds(),
        gripper,
        seed,
        membrane_control::sim_rig::sim_limits(max_force_n)?,
    )?;
    Ok((rig, labeller))
}

fn state_msg(s: &StateRecord) -> StateMsg {
    let w = s.wrench.to_vector6();
    let p = pose_to_vector6(&s.x_world_grasp);
    StateMsg {
        stamp_ns: s.stamp_ns,
        pooled_width: s.pooled[0].width as u32,
        pooled_height: s.pooled[0].height as u32,
        pooled_left: dataset::encode_f32(&s.pooled[0].data_m),
        pooled_right: dataset::encode_f32(&s.pooled[1].data_m),
        wrench_ft: std::array::from_fn(|i| w[i]),
        x_world_grasp: std::array::from_fn(|i| p[i]),
        grasp_width_m: s.grasp_width_m,
        estimate: s.estimate,
        estimate_in_contact: s.estimate_in_contact,
        estimate_fit_residual_m: s.estimate_fit_residual_m,
        estimate_ambiguous: s.estimate_ambiguous,
        max_deformation_m: s.max_deformation_m,
    }
}

fn label_msg(l: &Label) -> LabelMsg {
    LabelMsg {
        in_hand: l.in_hand,
        grip_n: l.grip_n,
        patch_area_m2: l.patch_area_m2,
        env_force_world_n: l.env_force_world_n,
        env_contact: l.env_contact,
        slip_translation: l.slip_translation,
        slip_rotation: l.slip_rotation,
        env_sliding: l.env_sliding,
        dropped: l.dropped,
        converged: l.converged,
        hidden: l.hidden.map(|h| HiddenMsg {
            anchor_tool_m: h.anchor_tool_m,
            anchor_theta_rad: h.anchor_theta_rad,
            grasp_stiffness: h.grasp_stiffness,
            env_elastic_m: h.env_elastic_m,
            membrane_force_g: h.membrane_force_g,
            wrench_ft_true: h.wrench_ft_true,
        }),
    }
}

/// A finished block, ready to write.
pub struct BlockData {
    header: BlockMsg,
    samples: Vec<(TransitionMsg, GroundTruthMsg)>,
    end: BlockEndMsg,
}

fn block_data(
    task: &str,
    tool: &ToolModel,
    plan: &BlockPlan,
    outcome: BlockOutcome,
    truth: bool,
) -> BlockData {
    let points: Vec<f32> = tool
        .points_tool
        .iter()
        .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect();
    let header = BlockMsg {
        timestamp: Time::from_ns(0),
        task: task.to_owned(),
        tool: tool.name.clone(),
        tool_kind: match tool.kind {
            ToolKind::Marker => "marker".into(),
            ToolKind::Pivot => "pivot".into(),
        },
        split: match tool.split {
            Split::Train => "train".into(),
            Split::Test => "test".into(),
        },
        block: plan.block as u64,
        first_index: plan.first_index,
        samples: plan.samples as u64,
        seed: plan.seed,
        point_count: tool.points_tool.len() as u64,
        points_tool: dataset::encode_f32(&points),
        ground_truth: truth,
    };
    let samples = outcome
        .samples
        .iter()
        .enumerate()
        .map(|(k, s): (usize, &Sample)| {
            let index = plan.first_index + k as u64;
            let a = s.action;
            (
                TransitionMsg {
                    timestamp: Time::from_ns(0),
                    index,
                    block: plan.block as u64,
                    tool: tool.name.clone(),
                    episode: s.episode,
                    step: s.step,
                    policy: s.policy.name().to_owned(),
                    action: ActionMsg {
                        grasp_width_m: a.grasp_width_m,
                        dy_m: a.dy_m,
                        dz_m: a.dz_m,
                        dphi_rad: a.dphi_rad,
                    },
                    t: state_msg(&s.t),
                    t1: state_msg(&s.t1),
                },
                GroundTruthMsg {
                    timestamp: Time::from_ns(0),
                    index,
                    t: s.t.label.as_ref().map(label_msg),
                    t1: s.t1.label.as_ref().map(label_msg),
                },
            )
        })
        .collect();
    let end = BlockEndMsg {
        timestamp: Time::from_ns(0),
        tool: tool.name.clone(),
        block: plan.block as u64,
        samples: outcome.samples.len() as u64,
        episodes: u64::from(outcome.episodes),
        discarded: outcome
            .discarded
            .iter()
            .map(|(k, v)| (k.clone(), u64::from(*v)))
            .collect(),
        ends: outcome
            .ends
            .iter()
            .map(|(k, v)| (k.clone(), u64::from(*v)))
            .collect(),
    };
    BlockData {
        header,
        samples,
        end,
    }
}

/// Runs one block on a fresh world.
fn run_block(
    tasks: &AnyTask,
    gripper: &GripperModel,
    tool: &ToolModel,
    observer: &ObservationModel,
    plan: &BlockPlan,
    max_force_n: f64,
    progress: &mut dyn FnMut(usize),
) -> Result<BlockData> {
    let (mut rig, mut labeller) = build_rig(tasks, gripper, plan.seed, max_force_n)?;
    let outcome = collect_block(
        tasks,
        &mut rig,
        &mut labeller,
        tool,
        observer,
        plan.seed,
        plan.samples,
        progress,
    )
    .with_context(|| format!("tool {}, block {}", tool.name, plan.block))?;
    Ok(block_data(tasks.name().as_str(), tool, plan, outcome, true))
}

/// Writes a finished block, without its first `skip` samples (kept from an interrupted file)
/// and without its header when `header_kept`.
fn write_block(
    writer: &mut DatasetWriter,
    data: &BlockData,
    skip: usize,
    header_kept: bool,
) -> Result<()> {
    if !header_kept {
        writer.block(&data.header)?;
    }
    for (tr, gt) in data.samples.iter().skip(skip) {
        if data.header.ground_truth {
            writer.sample(tr, gt)?;
        } else {
            writer.transition(tr)?;
        }
    }
    let last = data.header.first_index + data.header.samples.saturating_sub(1);
    writer.block_end(last, &data.end)?;
    writer.flush()?;
    Ok(())
}

/// Where an interrupted file stands.
#[derive(Debug, Default)]
pub struct ResumePoint {
    /// The messages to keep, in order.
    pub kept: Vec<RecordedMessage>,
    /// Blocks completed (header, samples and trailer present).
    pub complete_blocks: usize,
    /// Samples of the next block already present (its header is kept too when > 0 or when
    /// `header_kept`).
    pub partial_samples: usize,
    /// Whether the next block's header is among the kept messages.
    pub header_kept: bool,
    /// Complete samples kept.
    pub samples: u64,
}

/// Reads the valid prefix of `path` and finds where to continue, checking its blocks against
/// the shard's plan.
///
/// With `whole_blocks` (a robot's run, which cannot regenerate a block's first samples) an
/// unfinished block is dropped and collected again from its start.
pub fn resume_point(
    path: &Path,
    shard_blocks: &[BlockPlan],
    tool_names: &[&str],
    whole_blocks: bool,
) -> Result<ResumePoint> {
    let mut messages = Vec::new();
    for m in McapReader::open(path)? {
        match m {
            Ok(m) => messages.push(m),
            // A killed run ends in a partial chunk: keep what came before.
            Err(_) => break,
        }
    }
    // Cut after the last complete sample (its ground truth, or its transition in a block
    // without ground truth) or block trailer.
    let mut keep = 0;
    let mut truth = true;
    for (i, m) in messages.iter().enumerate() {
        match m.channel.topic.as_str() {
            dataset::BLOCK => {
                truth = serde_json::from_slice::<BlockMsg>(&m.data)
                    .map(|b| b.ground_truth)
                    .unwrap_or(true);
            }
            dataset::BLOCK_END => keep = i + 1,
            dataset::GROUND_TRUTH if !whole_blocks => keep = i + 1,
            dataset::TRANSITION if !whole_blocks && !truth => keep = i + 1,
            _ => {}
        }
    }
    messages.truncate(keep);
    let mut point = ResumePoint::default();
    let mut in_block = false;
    for m in &messages {
        match m.channel.topic.as_str() {
            dataset::BLOCK => {
                let b: BlockMsg = serde_json::from_slice(&m.data)?;
                let Some(plan) = shard_blocks.get(point.complete_blocks) else {
                    bail!(
                        "{}: holds more blocks than this run plans; use the same arguments to resume",
                        path.display()
                    );
                };
                if b.tool != tool_names[plan.tool]
                    || b.block != plan.block as u64
                    || b.first_index != plan.first_index
                    || b.seed != plan.seed
                    || b.samples != plan.samples as u64
                {
                    bail!(
                        "{}: block {} of tool {} does not match this run's plan (tool {}, block {}); resume with the arguments that started it",
                        path.display(),
                        b.block,
                        b.tool,
                        tool_names[plan.tool],
                        plan.block
                    );
                }
                in_block = true;
                truth = b.ground_truth;
                point.header_kept = true;
                point.partial_samples = 0;
            }
            dataset::GROUND_TRUTH if truth => {
                point.partial_samples += 1;
                point.samples += 1;
            }
            dataset::TRANSITION if !truth => {
                point.partial_samples += 1;
                point.samples += 1;
            }
            dataset::BLOCK_END => {
                if !in_block {
                    bail!("{}: a block trailer without its header", path.display());
                }
                in_block = false;
                point.complete_blocks += 1;
                point.partial_samples = 0;
                point.header_kept = false;
            }
            _ => {}
        }
    }
    // Drop a trailing transition without its ground truth (cannot happen after the cut) and
    // keep exactly the complete part.
    point.kept = messages;
    Ok(point)
}

fn cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat (utime, stime), counted from after the command name.
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// Runs `cargo xtask collect`.
pub fn run(args: CollectArgs) -> Result<()> {
    let started = Instant::now();
    let max_force_n = args.max_force_n;
    if max_force_n.is_nan() || max_force_n <= 0.0 {
        bail!("--max-force-n {max_force_n} must be a positive number of newtons");
    }
    let cpu0 = cpu_time_s();
    let tasks = match (args.task.load()?, &args.path) {
        (AnyTask::Drawing(t), Some(spec)) => {
            AnyTask::Drawing(t.with_path(membrane_control::tools::resolve_path(
                spec,
                args.path_origin.as_deref(),
                args.path_size,
            )?)?)
        }
        (_, Some(_)) => bail!("--path is for drawing collection"),
        (t, None) => {
            if args.path_origin.is_some() || args.path_size.is_some() {
                bail!("--path-origin and --path-size place a --path SVG file; no --path given");
            }
            t
        }
    };
    let tasks = Arc::new(tasks);
    let task_name = args.task.as_str();
    let tools = Arc::new(resolve_tools(&args.tools, args.task)?);
    let names: Vec<&str> = tools.iter().map(|t| t.name.as_str()).collect();
    let samples = args
        .samples
        .unwrap_or(tasks.samples_per_tool() * tools.len());
    if samples == 0 {
        bail!("--samples must be at least 1");
    }
    let block_samples = args.block_samples.unwrap_or(tasks.block_samples());
    if block_samples == 0 {
        bail!("--block-samples must be at least 1");
    }
    let (shard, shards) = match &args.shard {
        Some(s) => parse_shard(s)?,
        None => (0, 1),
    };
    let all = plan(tools.len(), samples, block_samples, &names, args.seed);
    let mine: Vec<BlockPlan> = all
        .iter()
        .filter(|b| b.ordinal % shards == shard)
        .cloned()
        .collect();
    let out = args.out.clone().unwrap_or_else(|| {
        crate::project_root()
            .join("out")
            .join("collect")
            .join(format!("{task_name}.mcap"))
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let ros2 = args.backend == Backend::Ros2;
    if ros2 && shards > 1 {
        bail!("--shard: a robot collects one block after the other; shard only --backend sim");
    }
    let point = if args.resume && out.exists() {
        resume_point(&out, &mine, &names, ros2)?
    } else {
        if args.resume {
            eprintln!("{}: nothing to resume, starting a new file", out.display());
        }
        ResumePoint::default()
    };
    let resumed_samples = point.samples;
    let tmp = out.with_extension("mcap.partial");
    let options = RecorderOptions {
        flush_every_messages: 64,
        ..RecorderOptions::default()
    };
    let mut writer = DatasetWriter::create(if args.resume { &tmp } else { &out }, options)?;
    for m in &point.kept {
        writer.copy(m)?;
    }
    writer.flush()?;
    let todo: Vec<BlockPlan> = mine[point.complete_blocks..].to_vec();
    let skip_first = point.partial_samples;
    let header_kept = point.header_kept;
    let total_todo: usize = todo.iter().map(|b| b.samples).sum::<usize>() - skip_first;

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b =
            ProgressBar::with_draw_target(Some(total_todo as u64), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template(
                "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} samples, {per_sec}, ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("collect {task_name}"));
        b
    };

    let gripper = GripperModel::load_default()?;
    let settings = ObservationSettings::load_default()?;
    if ros2 {
        let result = ros2::collect(
            &args,
            &tasks,
            &tools,
            &todo,
            &gripper,
            &settings,
            &mut writer,
            &bar,
        );
        bar.finish_and_clear();
        writer.finish()?;
        if args.resume {
            std::fs::rename(&tmp, &out).with_context(|| format!("replacing {}", out.display()))?;
        }
        let written = result.map_err(|e| {
            e.context(format!(
                "collect stopped; {} holds the blocks before (resume with --resume: it starts \
                 again at the unfinished block)",
                out.display()
            ))
        })?;
        return finish(
            &args,
            &out,
            started,
            cpu0,
            written as u64,
            resumed_samples,
            1,
        );
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1)
        .min(todo.len().max(1));
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<(usize, Result<BlockData>)>();
    let failed = Mutex::new(None::<anyhow::Error>);
    std::thread::scope(|scope| -> Result<()> {
        for _ in 0..threads {
            let tx = tx.clone();
            let (tasks, tools, todo, next, gripper, settings, bar) =
                (&tasks, &tools, &todo, &next, &gripper, &settings, &bar);
            scope.spawn(move || {
                let mut observers: HashMap<usize, ObservationModel> = HashMap::new();
                loop {
                    let j = next.fetch_add(1, Ordering::SeqCst);
                    let Some(plan) = todo.get(j) else { break };
                    let tool = &tools[plan.tool];
                    let result = (|| -> Result<BlockData> {
                        let observer =
                            observer_for(&mut observers, plan.tool, tool, gripper, settings)?;
                        let skip = if j == 0 { skip_first } else { 0 };
                        let mut last = 0usize;
                        let mut progress = |n: usize| {
                            let counted = n.saturating_sub(skip);
                            if counted > last {
                                bar.inc((counted - last) as u64);
                                last = counted;
                            }
                        };
                        run_block(
                            tasks,
                            gripper,
                            tool,
                            observer,
                            plan,
                            max_force_n,
                            &mut progress,
                        )
                    })();
                    let stop = result.is_err();
                    if tx.send((j, result)).is_err() || stop {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut pending: BTreeMap<usize, BlockData> = BTreeMap::new();
        let mut next_write = 0usize;
        for (j, result) in rx {
            match result {
                Ok(data) => {
                    pending.insert(j, data);
                }
                Err(e) => {
                    // Let the workers stop: nothing after this block can be written in order.
                    next.store(usize::MAX / 2, Ordering::SeqCst);
                    *failed.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                    break;
                }
            }
            while let Some(data) = pending.remove(&next_write) {
                let skip = if next_write == 0 { skip_first } else { 0 };
                write_block(&mut writer, &data, skip, next_write == 0 && header_kept)?;
                next_write += 1;
            }
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    if let Some(e) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        writer.finish()?;
        if args.resume {
            std::fs::rename(&tmp, &out)?;
        }
        return Err(e.context(format!(
            "collect stopped; {} holds the blocks before the failure (resume with --resume)",
            out.display()
        )));
    }
    writer.finish()?;
    if args.resume {
        std::fs::rename(&tmp, &out).with_context(|| format!("replacing {}", out.display()))?;
    }
    finish(
        &args,
        &out,
        started,
        cpu0,
        total_todo as u64,
        resumed_samples,
        threads,
    )
}

/// Writes the summary of a finished file and prints its figures.
fn finish(
    args: &CollectArgs,
    out: &Path,
    started: Instant,
    cpu0: Option<f64>,
    new_samples: u64,
    resumed_samples: u64,
    threads: usize,
) -> Result<()> {
    let task_name = args.task.as_str();
    let wall_s = started.elapsed().as_secs_f64();
    let cpu_s = match (cpu0, cpu_time_s()) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let summary = crate::merge::summarize(
        out,
        &RunInfo {
            task: task_name.to_owned(),
            seed: args.seed,
            shard: args.shard.clone(),
            wall_time_s: wall_s,
            cpu_time_s: cpu_s,
            new_samples,
            resumed_from_samples: resumed_samples,
            threads,
        },
    )?;
    let path = crate::merge::summary_path(out);
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "{}: {} samples ({} new) in {:.1} s wall ({:.1} transitions/s){}; summary {}",
        out.display(),
        summary["samples"],
        new_samples,
        wall_s,
        new_samples as f64 / wall_s.max(1e-9),
        cpu_s.map_or(String::new(), |c| format!(", {c:.1} s CPU")),
        path.display()
    );
    if let Some(worst) = summary["perception"]["worst_tool"].as_str() {
        let s = &summary["perception"]["tools"][worst];
        let f = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.2}"));
        let (a, p) = (&s["angle_error_deg"], &s["position_error_mm"]);
        eprintln!(
            "perception, worst tool {worst}: angle error median {} / p90 {} / p99 {} deg, \
             position p90 {} mm, contact agreement {} (targets 2 / 5 / 15 deg, 3 mm, 0.9)",
            f(&a["median"]),
            f(&a["p90"]),
            f(&a["p99"]),
            f(&p["p90"]),
            f(&s["contact_agreement"])
        );
    } else if summary["ground_truth"] == false {
        eprintln!("perception: no ground truth in this file (a live robot): no figures");
    }
    Ok(())
}

/// How a file came about, for its summary.
#[derive(Debug, Clone, Default)]
pub struct RunInfo {
    /// Task name.
    pub task: String,
    /// Run seed.
    pub seed: u64,
    /// `I/N` when sharded.
    pub shard: Option<String>,
    /// Wall time of this run, s.
    pub wall_time_s: f64,
    /// CPU time of this process, s.
    pub cpu_time_s: Option<f64>,
    /// Samples produced by this run.
    pub new_samples: u64,
    /// Samples kept from an interrupted file.
    pub resumed_from_samples: u64,
    /// Worker threads.
    pub threads: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(task: TaskName, tools: &str, samples: usize, out: &Path) -> CollectArgs {
        CollectArgs {
            task,
            samples: Some(samples),
            tools: tools.to_owned(),
            out: Some(out.to_owned()),
            seed: 11,
            shard: None,
            resume: false,
            block_samples: Some(2),
            threads: Some(2),
            quiet: true,
            backend: Backend::Sim,
            max_force_n: 40.0,
            path: None,
            path_origin: None,
            path_size: None,
            ros2: ConnectArgs::default(),
        }
    }

    /// Every message with its header fields, for comparing files.
    fn messages(path: &Path) -> Vec<(String, u64, u64, u32, Vec<u8>)> {
        McapReader::open(path)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.topic.clone(),
                    m.log_time_ns,
                    m.publish_time_ns,
                    m.sequence,
                    m.data,
                )
            })
            .collect()
    }

    #[test]
    fn merged_shards_and_resumed_runs_equal_one_run() {
        let dir = tempfile::tempdir().unwrap();
        let full = dir.path().join("full.mcap");
        run(args(TaskName::Drawing, "hex_marker,sharpie_fine", 6, &full)).unwrap();
        let one = messages(&full);
        let gt = one.iter().filter(|m| m.0 == dataset::GROUND_TRUTH).count();
        assert_eq!(gt, 6);
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(crate::merge::summary_path(&full)).unwrap(),
        )
        .unwrap();
        assert_eq!(summary["samples"], 6);
        assert_eq!(summary["blocks"], 4);

        // The reader yields every transition as f32 arrays, with the tools' points.
        let mut reader = dataset::DatasetReader::open(&full).unwrap();
        let mut arrays = dataset::TransitionArrays::default();
        assert_eq!(reader.read_into(&mut arrays, 100).unwrap(), 6);
        assert_eq!(arrays.pooled_t.len(), 6 * 2 * dataset::POOLED_LEN);
        assert_eq!(arrays.action.len(), 24);
        assert_eq!(reader.tools().len(), 2);
        assert_eq!(reader.tools()["hex_marker"].points_tool.len(), 3 * 1024);

        // Shards 0/3, 1/3, 2/3 merged equal the unsharded run.
        let mut shards = Vec::new();
        for i in 0..3 {
            let p = dir.path().join(format!("shard{i}.mcap"));
            let mut a = args(TaskName::Drawing, "hex_marker,sharpie_fine", 6, &p);
            a.shard = Some(format!("{i}/3"));
            run(a).unwrap();
            shards.push(p);
        }
        let merged = dir.path().join("merged.mcap");
        crate::merge::merge(&merged, &shards).unwrap();
        assert_eq!(messages(&merged), one, "merged shards differ from one run");
        // Merging a shard twice is refused.
        let twice = [shards[0].clone(), shards[0].clone()];
        assert!(crate::merge::merge(&dir.path().join("twice.mcap"), &twice).is_err());

        // A file cut anywhere (a killed run) resumes to the same contents.
        let bytes = std::fs::read(&full).unwrap();
        for frac in [0.05, 0.35, 0.6, 0.9] {
            let cut = dir
                .path()
                .join(format!("cut{}.mcap", (frac * 100.0) as u32));
            std::fs::write(&cut, &bytes[..(bytes.len() as f64 * frac) as usize]).unwrap();
            let mut a = args(TaskName::Drawing, "hex_marker,sharpie_fine", 6, &cut);
            a.resume = true;
            run(a).unwrap();
            assert_eq!(messages(&cut), one, "resumed at {frac} of the file");
        }
        // Resuming with other arguments is refused.
        let cut = dir.path().join("other.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let mut a = args(TaskName::Drawing, "hex_marker,sharpie_fine", 6, &cut);
        a.resume = true;
        a.seed = 12;
        let err = run(a).unwrap_err().to_string();
        assert!(err.contains("plan"), "{err}");
    }

    #[test]
    fn pivoting_collects_a_tiny_run() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("piv.mcap");
        run(args(TaskName::Pivoting, "brush", 3, &out)).unwrap();
        let n = dataset::DatasetReader::open(&out).unwrap().count();
        assert_eq!(n, 3);
    }

    #[test]
    fn augment_selects_the_procedural_pivoting_tools_and_no_marker() {
        let tools = resolve_tools("augment", TaskName::Pivoting).unwrap();
        assert_eq!(tools.len(), 32);
        assert!(tools.iter().all(|t| t.name.starts_with("augment_")));
        let both = resolve_tools("train,augment", TaskName::Pivoting).unwrap();
        assert_eq!(both.len(), 37);
        let err = resolve_tools("augment", TaskName::Drawing)
            .unwrap_err()
            .to_string();
        assert!(err.contains("augment") && err.contains("Marker"), "{err}");
    }

    #[test]
    fn unknown_tools_and_malformed_urdfs_are_clear_errors() {
        let err = resolve_tools("no_such_marker", TaskName::Drawing)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no_such_marker") && err.contains("hex_marker"),
            "{err}"
        );
        let err = resolve_tools("brush", TaskName::Drawing)
            .unwrap_err()
            .to_string();
        assert!(err.contains("brush") && err.contains("Marker"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("broken_tool.urdf");
        std::fs::write(&bad, "<robot name=\"broken\"><link name=\"a\"></robot>").unwrap();
        let err = format!(
            "{:#}",
            resolve_tools(bad.to_str().unwrap(), TaskName::Drawing).unwrap_err()
        );
        assert!(err.contains("broken_tool.urdf"), "{err}");
        // Any tool URDF works: a copy of a shipped marker under another name.
        let src = membrane_scene::assets_dir().join("urdf/tools/hex_marker.urdf");
        let text = std::fs::read_to_string(src)
            .unwrap()
            .replace("name=\"hex_marker\"", "name=\"my_marker\"");
        let mine = dir.path().join("my_marker.urdf");
        std::fs::write(&mine, text).unwrap();
        let tools = resolve_tools(mine.to_str().unwrap(), TaskName::Drawing).unwrap();
        assert_eq!(tools[0].name, "my_marker");
        assert!(parse_shard("3/3").is_err() && parse_shard("a/2").is_err());
        assert_eq!(parse_shard("1/4").unwrap(), (1, 4));
    }
}
