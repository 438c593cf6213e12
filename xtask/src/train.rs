//! `cargo xtask train --data DATA.mcap... --out DIR [--config FILE] [--quick] [--synthetic]`:
//! reads the datasets of `cargo xtask collect` (grouped by task), trains the shared tactile
//! autoencoder on all their maps, pre-trains the PointNet, trains the learned dynamics models of every task (bubble dynamics,
//! linear, object-pose) over the shared latent, evaluates them with the fixed and Jacobian
//! baselines one step and 1..5 steps ahead on held-out sequences, and writes per model a
//! checkpoint, a per-epoch CSV and a loss-curve PNG, per task a horizon plot, and
//! `DIR/summary.json`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::plot::{self, Axis, Figure, Panel};
use anyhow::{Context, Result, bail};
use candle_core::Device;
use indicatif::{ProgressBar, ProgressStyle};
use membrane_dynamics::config::{LearningConfig, TrainConfig};
use membrane_dynamics::data::synthetic_linear;
use membrane_dynamics::eval::{EvalInput, StepErrors, horizon_errors};
use membrane_dynamics::shapes::procedural_set;
use membrane_dynamics::train::{
    EpochStats, Latents, TrainInput, TrainReport, encode_latents, fine_tune_model, train_model,
};
use membrane_dynamics::{
    AutoencoderCodec, DynamicsModel, EnsembleDynamics, FixedModel, JacobianModel, LatentCodec,
    LearnedDynamics, LearnedKind, LinearCodec, PointNet, StateKind, Transitions, checkpoint, off,
};
use membrane_sensors::record::dataset::{DatasetReader, Transition};
use serde_json::{Value, json};

/// Longest horizon of the rollout evaluation.
const MAX_HORIZON: usize = 5;

/// Arguments of `train`.
pub struct Args {
    pub data: Vec<PathBuf>,
    pub out: PathBuf,
    pub config: Option<PathBuf>,
    pub quick: bool,
    pub synthetic: bool,
    pub modelnet: Option<PathBuf>,
    /// Models to fine-tune (`latent.safetensors`, `pointnet.safetensors`,
    /// `TASK/MODEL.safetensors`) instead of training from scratch.
    pub init: Option<PathBuf>,
}

/// One task's transitions as the reader delivers them, converted by [`to_transitions`].
pub struct TaskData {
    pub task: String,
    pub transitions: Transitions,
}

/// The one conversion from dataset records into the dynamics crate's training struct: the
/// recorded per-transition arrays (already f32) are appended row by row; invalid map pixels
/// (NaN) become 0 (no deformation); transitions whose tool-pose estimate failed (NaN) are
/// dropped and counted.
pub fn to_transitions(
    records: impl IntoIterator<Item = Transition>,
    tools: &BTreeMap<String, Vec<[f32; 3]>>,
) -> Result<(Transitions, usize)> {
    let mut out = Transitions::default();
    let mut dropped = 0usize;
    for (name, points) in tools {
        out.tools.push(membrane_dynamics::ToolCloud {
            name: name.clone(),
            points_tool: points.clone(),
        });
    }
    for r in records {
        if r.estimate_t
            .iter()
            .chain(&r.estimate_t1)
            .any(|v| !v.is_finite())
        {
            dropped += 1;
            continue;
        }
        let tool = out
            .tools
            .iter()
            .position(|t| t.name == r.tool)
            .with_context(|| format!("transition of tool {:?} without its block header", r.tool))?;
        out.tool.push(tool as u32);
        out.episode.push(r.episode);
        out.step.push(r.step);
        let clean = |v: &[f32]| {
            v.iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect::<Vec<_>>()
        };
        out.maps_t.extend(clean(&r.pooled_t));
        out.maps_next.extend(clean(&r.pooled_t1));
        out.wrench_t.extend_from_slice(&r.wrench_t);
        out.wrench_next.extend_from_slice(&r.wrench_t1);
        out.pose_t.extend_from_slice(&r.pose_t);
        out.pose_next.extend_from_slice(&r.pose_t1);
        out.action.extend_from_slice(&r.action);
        out.tool_pose_t.extend_from_slice(&r.estimate_t);
        out.tool_pose_next.extend_from_slice(&r.estimate_t1);
    }
    out.validate()?;
    Ok((out, dropped))
}

/// The task a tool kind belongs to (`marker` tools draw, `pivot` tools pivot).
pub(crate) fn task_of(kind: &str) -> String {
    match kind {
        "marker" => "drawing".into(),
        "pivot" => "pivoting".into(),
        other => other.into(),
    }
}

/// One task's records and tools, as read from the files.
#[derive(Default)]
struct TaskRecords {
    records: Vec<Transition>,
    tools: BTreeMap<String, Vec<[f32; 3]>>,
}

/// Reads every dataset file (written by `cargo xtask collect`), groups the transitions by task
/// (from the tool kind of each block header) and converts them. Episodes are numbered run-wide
/// by (file, tool, block, episode), so files never merge episodes.
fn load_datasets(paths: &[PathBuf]) -> Result<(Vec<TaskData>, BTreeMap<String, usize>)> {
    if paths.is_empty() {
        bail!("no --data files given (or use --synthetic)");
    }
    let mut by_task: BTreeMap<String, TaskRecords> = BTreeMap::new();
    let mut episodes: HashMap<(usize, String, u64, u32), u32> = HashMap::new();
    for (file, path) in paths.iter().enumerate() {
        let mut reader = DatasetReader::open(path)
            .with_context(|| format!("opening dataset {}", path.display()))?;
        while let Some(t) = reader.next() {
            let t = t.with_context(|| format!("reading dataset {}", path.display()))?;
            let tool = reader.tools().get(&t.tool).with_context(|| {
                format!(
                    "{}: transition {} of tool {:?} before its block header",
                    path.display(),
                    t.index,
                    t.tool
                )
            })?;
            let entry = by_task.entry(task_of(&tool.kind)).or_default();
            if !entry.tools.contains_key(&t.tool) {
                let points = tool
                    .points_tool
                    .chunks_exact(3)
                    .map(|p| [p[0], p[1], p[2]])
                    .collect();
                entry.tools.insert(t.tool.clone(), points);
            }
            let next_id = episodes.len() as u32;
            let episode = *episodes
                .entry((file, t.tool.clone(), t.block, t.episode))
                .or_insert(next_id);
            // Training reads the episode id run-wide.
            let mut t = t;
            t.episode = episode;
            entry.records.push(t);
        }
    }
    let mut tasks = Vec::new();
    let mut dropped = BTreeMap::new();
    for (task, rec) in by_task {
        let (transitions, d) =
            to_transitions(rec.records, &rec.tools).with_context(|| format!("task {task}"))?;
        if transitions.len() < 10 {
            bail!(
                "task {task}: only {} usable transitions (need at least 10)",
                transitions.len()
            );
        }
        dropped.insert(task.clone(), d);
        tasks.push(TaskData { task, transitions });
    }
    Ok((tasks, dropped))
}

fn synthetic_tasks(codec: &LinearCodec, quick: bool) -> Vec<TaskData> {
    let (episodes, steps) = if quick { (40, 10) } else { (200, 20) };
    ["synthetic-a", "synthetic-b"]
        .iter()
        .enumerate()
        .map(|(i, task)| TaskData {
            task: task.to_string(),
            transitions: synthetic_linear(codec, episodes, steps, 100 + i as u64),
        })
        .collect()
}

/// Trains the shared tactile autoencoder on the maps at t and t+1 of every task, writes its
/// checkpoint, CSV and loss curve, and returns it as the dynamics' codec with its figures.
fn train_latent(
    tasks: &[TaskData],
    quick: bool,
    out: &Path,
    device: &Device,
    init: Option<&Path>,
) -> Result<(AutoencoderCodec, Value)> {
    let mut maps = Vec::new();
    for t in tasks {
        maps.extend_from_slice(&t.transitions.maps_t);
        maps.extend_from_slice(&t.transitions.maps_next);
    }
    let mut cfg = membrane_latent::TrainConfig::default();
    if quick {
        cfg.max_epochs = cfg.max_epochs.min(8);
        cfg.patience = cfg.patience.min(3);
    }
    let pb = ProgressBar::new(0);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
    {
        pb.set_style(style);
    }
    pb.set_prefix("latent");
    let init = match init {
        Some(dir) => {
            let weights = dir.join("latent.safetensors");
            let (ae, ckpt) = membrane_latent::checkpoint::load(&weights, device)
                .with_context(|| format!("loading {} to fine-tune", weights.display()))?;
            Some((ae, ckpt.normalisation))
        }
        None => None,
    };
    let mut show = |p: &membrane_latent::TrainProgress| {
        pb.set_length(p.total_steps as u64);
        pb.set_position(p.step as u64);
        let best = p
            .best
            .map_or(String::new(), |(e, v)| format!(" best {v:.4e}@{e}"));
        match p.val_mse {
            Some(val) => pb.set_message(format!(
                "epoch {} train {:.4e} val {val:.4e}{best}",
                p.epoch, p.train_mse
            )),
            None if p.step.is_multiple_of(8) => {
                pb.set_message(format!("epoch {} train {:.4e}{best}", p.epoch, p.train_mse))
            }
            None => {}
        }
    };
    let report = match &init {
        Some((ae, norm)) => {
            membrane_latent::fine_tune_with_progress(&maps, ae, *norm, &cfg, device, &mut show)?
        }
        None => membrane_latent::train_with_progress(&maps, &cfg, device, &mut show)?,
    };
    pb.finish_and_clear();
    let weights = out.join("latent.safetensors");
    report.save_checkpoint(&weights)?;
    report.write_csv(&out.join("latent.csv"))?;
    let curves: Vec<(usize, f64, f64)> = report
        .epochs
        .iter()
        .map(|e| (e.epoch, e.train_mse, e.val_mse))
        .collect();
    plot_loss_curves(
        &out.join("latent-loss.png"),
        "tactile autoencoder",
        "MSE of the normalised maps (train in batch-norm training mode)",
        &curves,
    )?;
    let best = report.best();
    let arch = report.config.architecture.clone();
    let figures = json!({
        "val_mse": best.val_map_mse_m2,
        "val_mse_normalised": best.val_mse,
        "best_epoch": best.epoch,
        "epochs": report.epochs.len(),
        "maps": report.split.0 + report.split.1,
        "architecture": arch,
        "decode_macs": arch.decode_macs()?,
        "train_wall_s": report.wall_s,
    });
    let description = format!(
        "membrane-latent {} {}",
        serde_json::to_string(&arch)?,
        membrane_latent::checkpoint::data_hash(&maps)
    );
    let codec = AutoencoderCodec::new(report.model, report.config.normalisation, description);
    Ok((codec, figures))
}

fn bar(len: u64, name: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>28} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_prefix(name.to_string());
    pb
}

fn step_json(e: &StepErrors) -> Value {
    json!({
        "horizon": e.horizon,
        "samples": e.samples,
        "latent_mse": e.latent_mse,
        "map_mse_m2": e.map_mse_m2,
        "pose_loss_m2": e.pose_loss_m2,
        "wrench_mse": e.wrench_mse,
        "grasp_pose_mse": e.grasp_pose_mse,
    })
}

fn val_json(one: &StepErrors, horizon: &[StepErrors], report: Option<&TrainReport>) -> Value {
    let mut v = json!({
        "val_wrench_mse": one.wrench_mse,
        "val_grasp_pose_mse": one.grasp_pose_mse,
        "horizon": horizon.iter().map(step_json).collect::<Vec<_>>(),
    });
    if let Some(l) = one.latent_mse {
        v["val_latent_mse"] = json!(l);
    }
    if let Some(m) = one.map_mse_m2 {
        v["val_map_mse_m2"] = json!(m);
    }
    if let Some(p) = one.pose_loss_m2 {
        v["val_pose_loss"] = json!(p);
    }
    if let Some(r) = report {
        v["best_epoch"] = json!(r.best_epoch);
        v["epochs"] = json!(r.epochs.len());
        v["val_loss"] = json!(r.best.loss);
        v["train_wall_s"] = json!(r.wall_s);
    }
    v
}

fn write_csv(path: &Path, epochs: &[EpochStats]) -> Result<()> {
    let mut s = String::from(
        "epoch,train_loss,val_loss,val_latent_mse,val_map_mse_m2,val_pose_loss,val_wrench_mse,val_grasp_pose_mse,best\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:e}"));
    for e in epochs {
        s += &format!(
            "{},{:e},{:e},{},{},{},{:e},{:e},{}\n",
            e.epoch,
            e.train_loss,
            e.val.loss,
            opt(e.val.latent_mse),
            opt(e.val.map_mse_m2),
            opt(e.val.pose_loss_m2),
            e.val.wrench_mse,
            e.val.grasp_pose_mse,
            e.is_best
        );
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// log10 of a positive loss; `None` for values a log axis cannot show.
fn log10(v: f64) -> Option<f64> {
    (v.is_finite() && v > 0.0).then(|| v.log10())
}

/// Training and validation loss per epoch, `(epoch, train, validation)`, on a log10 axis, in the
/// house style (`plot.rs`).
fn plot_loss_curves(
    path: &Path,
    title: &str,
    caption: &str,
    epochs: &[(usize, f64, f64)],
) -> Result<()> {
    let curve = |pick: fn(&(usize, f64, f64)) -> f64| -> Vec<(f64, f64)> {
        epochs
            .iter()
            .filter_map(|e| log10(pick(e)).map(|y| (e.0 as f64, y)))
            .collect()
    };
    let axis = |label: &str, min_span: f64| Axis {
        include_zero: false,
        ..Axis::new(label, min_span)
    };
    let figure = Figure {
        title: title.to_owned(),
        legend: vec!["train".into(), "validation".into()],
        panels: vec![Panel {
            x: axis("epoch", 2.0),
            y: axis("log10 loss", 0.5),
            series: vec![curve(|e| e.1), curve(|e| e.2)],
            caption: caption.to_owned(),
        }],
    };
    plot::write_png(path, &figure)
}

fn plot_losses(path: &Path, title: &str, epochs: &[EpochStats]) -> Result<()> {
    let curves: Vec<(usize, f64, f64)> = epochs
        .iter()
        .map(|e| (e.epoch, e.train_loss, e.val.loss))
        .collect();
    plot_loss_curves(
        path,
        title,
        "training loss (normalised terms) per epoch; the lowest validation epoch is kept",
        &curves,
    )
}

/// Prediction error against the rollout horizon, one curve per model, log10 axis.
fn plot_horizon(
    path: &Path,
    title: &str,
    curves: &[(String, Vec<f64>)],
    y_desc: &str,
) -> Result<()> {
    let figure = Figure {
        title: title.to_owned(),
        legend: curves.iter().map(|c| c.0.clone()).collect(),
        panels: vec![Panel {
            x: Axis {
                include_zero: false,
                ..Axis::new("horizon [steps]", 2.0)
            },
            y: Axis {
                include_zero: false,
                ..Axis::new(format!("log10 {y_desc}"), 0.5)
            },
            series: curves
                .iter()
                .map(|(_, ys)| {
                    ys.iter()
                        .enumerate()
                        .filter_map(|(h, &y)| log10(y).map(|l| ((h + 1) as f64, l)))
                        .collect()
                })
                .collect(),
            caption: format!("held-out sequences, 1 to {MAX_HORIZON} steps ahead"),
        }],
    };
    plot::write_png(path, &figure)
}

/// Runs the training job.
pub fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    let mut cfg = match &args.config {
        Some(p) => LearningConfig::from_file(p)?,
        None => LearningConfig::default(),
    };
    if args.quick {
        cfg.pointnet.epochs = cfg.pointnet.epochs.min(3);
        cfg.dynamics.epochs = cfg.dynamics.epochs.min(15);
        cfg.dynamics.patience = cfg.dynamics.patience.min(5);
    }
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let device = Device::Cpu;

    // Data and the shared latent: recorded datasets train the tactile autoencoder; the
    // synthetic tasks (an explicit option for tests and smoke runs) are linear in their own
    // codec's latent, so they use that codec.
    let linear = LinearCodec::random(11, 0.002, 0.001);
    let (tasks, dropped, codec, latent_json): (_, _, Box<dyn LatentCodec>, _) = if args.synthetic {
        if !args.data.is_empty() {
            bail!("--synthetic and --data exclude each other");
        }
        let tasks = synthetic_tasks(&linear, args.quick);
        let mut all_maps = Transitions::default();
        for t in &tasks {
            all_maps.append(&t.transitions);
        }
        let l = encode_latents(&linear, &all_maps, &device)?;
        let (_, val) = all_maps.split(cfg.dynamics.val_fraction, cfg.dynamics.seed);
        let mse = reconstruction_mse(&linear, &all_maps, &l, &val)?;
        let figures = json!({"val_mse": mse, "codec": linear.describe()});
        (tasks, BTreeMap::new(), Box::new(linear), figures)
    } else {
        let (tasks, dropped) = load_datasets(&args.data)?;
        let (codec, figures) =
            train_latent(&tasks, args.quick, out, &device, args.init.as_deref())?;
        (tasks, dropped, Box::new(codec), figures)
    };
    let codec: &dyn LatentCodec = codec.as_ref();

    // PointNet.
    let set = match &args.modelnet {
        Some(root) => off::load_modelnet(
            root,
            off::ModelNetSplit::Train,
            if args.quick { 10 } else { 100 },
            cfg.pointnet.network.points,
            cfg.pointnet.seed,
        )?,
        None => procedural_set(
            if args.quick { 12 } else { 60 },
            cfg.pointnet.network.points,
            cfg.pointnet.seed,
        )?,
    };
    let (pointnet, pre) = match &args.init {
        // Fine-tuning keeps the embedding the init's dynamics were trained on.
        Some(dir) => {
            let weights = dir.join("pointnet.safetensors");
            checkpoint::load_pointnet(&weights)
                .with_context(|| format!("loading {} to fine-tune", weights.display()))?
        }
        None => {
            let pb = bar(cfg.pointnet.epochs as u64, "pointnet");
            let trained = PointNet::pretrain(&set, &cfg.pointnet, &device, |e, loss| {
                pb.set_position(e as u64 + 1);
                pb.set_message(format!("cross-entropy {loss:.3}"));
            })?;
            pb.finish_with_message(format!("val accuracy {:.2}", trained.1.val_accuracy));
            trained
        }
    };
    checkpoint::save_pointnet(&pointnet, &pre, &out.join("pointnet.safetensors"))?;

    let mut per_task = BTreeMap::new();
    for task in &tasks {
        let data = &task.transitions;
        let dir = out.join(&task.task);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let latents: Latents = encode_latents(codec, data, &device)?;
        let (train, val) = data.split(cfg.dynamics.val_fraction, cfg.dynamics.seed);
        let eval = EvalInput {
            data,
            rows: &val,
            latents: Some(&latents),
            codec: Some(codec),
        };
        let mut models = BTreeMap::new();
        let mut curves_map = Vec::new();
        let mut curves_pose = Vec::new();
        let mut record = |name: &str,
                          model: &mut dyn DynamicsModel,
                          report: Option<&TrainReport>|
         -> Result<Value> {
            let one = horizon_errors(model, eval, 1)?.remove(0);
            let horizon = horizon_errors(model, eval, MAX_HORIZON)?;
            match model.state_kind() {
                StateKind::Latent => curves_map.push((
                    name.to_string(),
                    horizon.iter().filter_map(|e| e.map_mse_m2).collect(),
                )),
                StateKind::ToolPose => curves_pose.push((
                    name.to_string(),
                    horizon.iter().filter_map(|e| e.pose_loss_m2).collect(),
                )),
            }
            Ok(val_json(&one, &horizon, report))
        };
        for kind in LearnedKind::ALL {
            let name = kind.name();
            // Member 0 is the model; further members of an ensemble (`[dynamics] ensemble`)
            // see the same data and split with their own seed, saved as `NAME.i`.
            let mut members: Vec<LearnedDynamics> = Vec::new();
            let mut value = Value::Null;
            for i in 0..cfg.dynamics.ensemble {
                let file = membrane_dynamics::ensemble::member_stem(name, i);
                let member_cfg = TrainConfig {
                    seed: cfg.dynamics.seed.wrapping_add(i as u64),
                    ..cfg.dynamics.clone()
                };
                let pb = bar(cfg.dynamics.epochs as u64, &format!("{}/{file}", task.task));
                let input = TrainInput {
                    data,
                    train: &train,
                    val: &val,
                    codec: Some(codec),
                    latents: Some(&latents),
                    pointnet: &pointnet,
                };
                let mut show = |e: &EpochStats| {
                    pb.set_position(e.epoch as u64 + 1);
                    pb.set_message(format!("train {:.3e} val {:.3e}", e.train_loss, e.val.loss));
                };
                // Fine-tuning starts each member from its own weights, or the first's.
                let init_weights = args.init.as_ref().map(|dir| {
                    let own = dir.join(&task.task).join(format!("{file}.safetensors"));
                    if own.is_file() {
                        own
                    } else {
                        dir.join(&task.task).join(format!("{name}.safetensors"))
                    }
                });
                let (mut model, report) = match init_weights {
                    Some(w) => {
                        let init = checkpoint::load(&w, Some(kind))
                            .with_context(|| format!("loading {} to fine-tune", w.display()))?;
                        fine_tune_model(&init, input, &member_cfg, &device, &mut show)?
                    }
                    None => train_model(kind, input, &member_cfg, &device, &mut show)?,
                };
                pb.finish_with_message(format!(
                    "best val {:.3e} at epoch {}",
                    report.best.loss, report.best_epoch
                ));
                checkpoint::save(&model, &dir.join(format!("{file}.safetensors")))?;
                write_csv(&dir.join(format!("{file}.csv")), &report.epochs)?;
                if i == 0 {
                    plot_losses(
                        &dir.join(format!("{name}-loss.png")),
                        &format!("{} / {name}", task.task),
                        &report.epochs,
                    )?;
                    value = record(name, &mut model, Some(&report))?;
                }
                members.push(model);
            }
            if members.len() > 1 {
                let mut ensemble = EnsembleDynamics::new(members)?;
                value["ensemble"] = record(&format!("{name} (ensemble)"), &mut ensemble, None)?;
                value["ensemble"]["members"] = json!(cfg.dynamics.ensemble);
            }
            models.insert(name.to_string(), value);
        }
        models.insert(
            "fixed".into(),
            record("fixed", &mut FixedModel::new(StateKind::Latent), None)?,
        );
        models.insert(
            "jacobian".into(),
            record("jacobian", &mut JacobianModel::default(), None)?,
        );
        plot_horizon(
            &dir.join("horizon-maps.png"),
            &format!("{}: decoded map error", task.task),
            &curves_map,
            "map MSE [m^2]",
        )?;
        plot_horizon(
            &dir.join("horizon-pose.png"),
            &format!("{}: object-pose loss", task.task),
            &curves_pose,
            "pose loss [m^2]",
        )?;
        per_task.insert(
            task.task.clone(),
            json!({
                "transitions": data.len(),
                "dropped_without_estimate": dropped.get(&task.task).copied().unwrap_or(0),
                "train": train.len(),
                "val": val.len(),
                "models": models,
            }),
        );
    }
    // Top-level "models": the first task's (with one task, exactly its figures); every task
    // under "tasks".
    let first_models = per_task
        .values()
        .next()
        .map(|t| t["models"].clone())
        .unwrap_or(json!({}));
    let summary = json!({
        "latent": latent_json,
        "pointnet": {"classes": pre.classes, "val_accuracy": pre.val_accuracy, "train_accuracy": pre.train_accuracy},
        "models": first_models,
        "tasks": per_task,
        "wall_s": start.elapsed().as_secs_f64(),
    });
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    membrane_output::outln!("wrote {}", path.display());
    Ok(())
}

fn reconstruction_mse(
    codec: &LinearCodec,
    data: &Transitions,
    l: &Latents,
    rows: &[usize],
) -> Result<f64> {
    let mut maps = vec![0.0f32; membrane_dynamics::MAP_LEN];
    let mut sum = 0.0f64;
    for &r in rows {
        codec.decode_into(&l.t[r * 15..r * 15 + 15], &mut maps);
        sum += maps
            .iter()
            .zip(&data.maps_t[r * 1000..r * 1000 + 1000])
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            / 1000.0;
    }
    Ok(sum / rows.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_sensors::record::RecorderOptions;
    use membrane_sensors::record::dataset::{
        ActionMsg, BlockEndMsg, BlockMsg, DatasetWriter, GroundTruthMsg, StateMsg, TransitionMsg,
        encode_f32,
    };
    use membrane_sensors::record::schema::Time;

    fn state(step: u32, estimate: Option<[f64; 3]>) -> StateMsg {
        let map: Vec<f32> = (0..500)
            .map(|i| 1e-4 * (i + step as usize) as f32)
            .collect();
        StateMsg {
            stamp_ns: u64::from(step) * 1000,
            pooled_width: 25,
            pooled_height: 20,
            pooled_left: encode_f32(&map),
            pooled_right: encode_f32(&map),
            wrench_ft: [0.1 * f64::from(step), 0.0, -1.0, 0.0, 0.0, 0.0],
            x_world_grasp: [0.0, 0.001 * f64::from(step), 0.3, 0.0, 0.0, 0.0],
            grasp_width_m: 0.02,
            estimate,
            estimate_in_contact: true,
            estimate_fit_residual_m: estimate.map(|_| 0.0005),
            estimate_ambiguous: false,
            max_deformation_m: 0.001,
        }
    }

    /// Writes two blocks (a marker and a pivot tool) of two 3-step episodes each; the pivot
    /// tool's last transition has no pose estimate.
    fn write_dataset(path: &Path) -> Result<()> {
        write_dataset_with(path, true)
    }

    /// [`write_dataset`], with or without ground truth (a live robot's file has none).
    fn write_dataset_with(path: &Path, truth: bool) -> Result<()> {
        let mut w = DatasetWriter::create(path, RecorderOptions::default())?;
        let mut index = 0u64;
        let truth_msg = truth;
        for (b, (tool, kind)) in [("marker-a", "marker"), ("pivot-a", "pivot")]
            .into_iter()
            .enumerate()
        {
            let points = encode_f32(&[0.0, 0.0, 0.01, 0.0, 0.0, -0.01, 0.005, 0.0, 0.0]);
            w.block(&BlockMsg {
                timestamp: Time::from_ns(0),
                task: if kind == "marker" {
                    "drawing"
                } else {
                    "pivoting"
                }
                .into(),
                tool: tool.into(),
                tool_kind: kind.into(),
                split: "train".into(),
                block: 0,
                first_index: index,
                samples: 6,
                seed: b as u64,
                point_count: 3,
                points_tool: points,
                ground_truth: truth,
            })?;
            for episode in 0..2u32 {
                for step in 0..3u32 {
                    let est = Some([0.0, 0.001 * f64::from(step), 0.01]);
                    let last = kind == "pivot" && episode == 1 && step == 2;
                    let t = TransitionMsg {
                        timestamp: Time::from_ns(0),
                        index,
                        block: 0,
                        tool: tool.into(),
                        episode,
                        step,
                        policy: "random_line".into(),
                        action: ActionMsg {
                            grasp_width_m: 0.02,
                            dy_m: 0.001,
                            dz_m: 0.0,
                            dphi_rad: 0.0,
                        },
                        t: state(step, est),
                        t1: state(step + 1, if last { None } else { est }),
                    };
                    let gt = GroundTruthMsg {
                        timestamp: Time::from_ns(0),
                        index,
                        t: None,
                        t1: None,
                    };
                    if truth_msg {
                        w.sample(&t, &gt)?;
                    } else {
                        w.transition(&t)?;
                    }
                    index += 1;
                }
            }
            w.block_end(
                index - 1,
                &BlockEndMsg {
                    timestamp: Time::from_ns(0),
                    tool: tool.into(),
                    block: 0,
                    samples: 6,
                    episodes: 2,
                    discarded: BTreeMap::new(),
                    ends: BTreeMap::new(),
                },
            )?;
        }
        w.finish()?;
        Ok(())
    }

    #[test]
    fn reads_collected_datasets_by_task() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("d.mcap");
        write_dataset(&path)?;
        // The same file twice: its episodes must not merge with themselves.
        let (tasks, dropped) = load_datasets(&[path.clone(), path])?;
        let names: Vec<&str> = tasks.iter().map(|t| t.task.as_str()).collect();
        assert_eq!(names, ["drawing", "pivoting"]);
        let drawing = &tasks[0].transitions;
        assert_eq!(drawing.len(), 12);
        assert_eq!(drawing.tools.len(), 1);
        assert_eq!(drawing.tools[0].points_tool[2], [0.005, 0.0, 0.0]);
        let mut episodes = drawing.episode.clone();
        episodes.dedup();
        assert_eq!(episodes.len(), 4);
        assert_eq!(tasks[1].transitions.len(), 10);
        assert_eq!(dropped["pivoting"], 2);
        assert_eq!(dropped["drawing"], 0);
        // Maps and wrenches arrive as written (right bubble after left; t+1 one step on).
        assert!((drawing.maps_t[501] - 1e-4).abs() < 1e-9);
        assert!((drawing.maps_next[0] - 1e-4).abs() < 1e-9);
        assert!((drawing.wrench_next[0] - 0.1).abs() < 1e-6);
        Ok(())
    }

    #[test]
    fn a_dataset_without_ground_truth_trains_as_one_with_it() -> Result<()> {
        let dir = tempfile::tempdir()?;
        let (with, without) = (dir.path().join("sim.mcap"), dir.path().join("live.mcap"));
        write_dataset_with(&with, true)?;
        write_dataset_with(&without, false)?;
        let n_truth = |p: &Path| -> usize {
            membrane_sensors::record::McapReader::open(p)
                .unwrap()
                .filter(|m| {
                    m.as_ref().unwrap().channel.topic
                        == membrane_sensors::record::dataset::GROUND_TRUTH
                })
                .count()
        };
        assert_eq!((n_truth(&with), n_truth(&without)), (12, 0));
        // Each file twice (a task needs at least 10 usable transitions).
        let (a, da) = load_datasets(&[with.clone(), with])?;
        let (b, db) = load_datasets(&[without.clone(), without])?;
        assert_eq!(da, db);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.task, y.task);
            assert_eq!(x.transitions.len(), y.transitions.len());
            assert_eq!(x.transitions.maps_t, y.transitions.maps_t);
            assert_eq!(x.transitions.action, y.transitions.action);
        }
        Ok(())
    }

    #[test]
    fn missing_or_mixed_inputs_are_errors() {
        assert!(load_datasets(&[]).is_err());
        let Err(err) = load_datasets(&[PathBuf::from("/nonexistent/d.mcap")]) else {
            panic!("a missing file must be an error");
        };
        assert!(
            format!("{err:#}").contains("/nonexistent/d.mcap"),
            "{err:#}"
        );
    }
}
