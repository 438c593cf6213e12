//! `cargo xtask demo` and `cargo xtask reproduce`: the whole pipeline in one process: collect
//! both tasks' datasets in the simulator, train the latent and every dynamics model, evaluate
//! both tasks on the train and test tools, write `DIR/table.md` and the figures and print the
//! table. `demo` runs it at reduced size, `reproduce` at the paper's.
//!
//! Layout of `DIR`: `data/TASK.mcap` (+ summary; pivoting also `data/pivoting-augment.mcap`, the
//! procedural tools of `assets/urdf/augment/`), `models/` (what `cargo xtask train` writes,
//! the layout of `assets/models`), and the evaluation's outputs. A finished dataset is kept
//! and not collected again when the command is re-run (collect's resume).

use crate::collect::{self, CollectArgs};
use crate::eval::{self, EvalArgs, TaskName};
use crate::train;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `demo` and `reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct PipelineArgs {
    /// Output directory (default `results/demo` or `results/reproduce` under the workspace
    /// root).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of collection and evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads of collection and evaluation (default: the available cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// The size of a pipeline run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    /// Reduced: a few hundred samples per task, quick training, 2 trials per tool.
    Demo,
    /// The paper's: 4000 samples per task, full training, 10 trials per tool.
    Paper,
}

impl Size {
    fn samples_per_task(self) -> usize {
        match self {
            Self::Demo => 300,
            Self::Paper => 4000,
        }
    }

    fn trials(self) -> usize {
        match self {
            Self::Demo => 2,
            Self::Paper => 10,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Demo => "demo",
            Self::Paper => "reproduce",
        }
    }
}

/// The settings of one pipeline run (what the commands and the end-to-end test pass).
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// Output directory.
    pub out: PathBuf,
    /// Samples collected per task.
    pub samples_per_task: usize,
    /// Samples per collect block (default: the task's).
    pub block_samples: Option<usize>,
    /// Quick training.
    pub quick: bool,
    /// The evaluation's settings (`out` and `models` are set by the pipeline).
    pub eval: EvalArgs,
    /// Worker threads.
    pub threads: Option<usize>,
    /// No progress bars.
    pub quiet: bool,
}

/// Runs `pipeline`; returns the table.
pub fn run_pipeline(p: &Pipeline) -> Result<String> {
    let started = Instant::now();
    let data_dir = p.out.join("data");
    let models = p.out.join("models");
    std::fs::create_dir_all(&data_dir)
        .with_context(|| format!("creating {}", data_dir.display()))?;
    let mut data = Vec::new();
    // Each task's train tools, and for pivoting the procedural tools of `assets/urdf/augment/`
    // besides them, twice the samples for their 32 tools (docs/learning.md, "Procedural tools
    // in the training data").
    let sets = [
        (TaskName::Drawing, "train", "drawing", 1),
        (TaskName::Pivoting, "train", "pivoting", 1),
        (TaskName::Pivoting, "augment", "pivoting-augment", 2),
    ];
    for (task, tools, name, factor) in sets {
        let file = data_dir.join(format!("{name}.mcap"));
        let t0 = Instant::now();
        collect::run(CollectArgs {
            task,
            samples: Some(p.samples_per_task * factor),
            tools: tools.into(),
            out: Some(file.clone()),
            seed: p.eval.seed,
            shard: None,
            resume: true,
            block_samples: p.block_samples,
            threads: p.threads,
            quiet: p.quiet,
            backend: membrane_app::connect::Backend::Sim,
            max_force_n: 40.0,
            path: None,
            path_origin: None,
            path_size: None,
            ros2: Default::default(),
        })
        .with_context(|| format!("collecting {name}"))?;
        eprintln!("collect {name}: {:.0} s", t0.elapsed().as_secs_f64());
        data.push(file);
    }
    let t0 = Instant::now();
    train::run(train::Args {
        data,
        out: models.clone(),
        config: None,
        quick: p.quick,
        synthetic: false,
        modelnet: None,
        init: None,
    })
    .context("training")?;
    eprintln!("train: {:.0} s", t0.elapsed().as_secs_f64());
    for task in [TaskName::Drawing, TaskName::Pivoting] {
        let args = EvalArgs {
            models: Some(models.clone()),
            out: Some(p.out.clone()),
            threads: p.threads,
            quiet: p.quiet,
            ..p.eval.clone()
        };
        eval::run(task, &args).with_context(|| format!("evaluating {task}"))?;
    }
    let table = eval::table_markdown(&p.out)?;
    eprintln!(
        "pipeline: {:.0} s in all; results in {}",
        started.elapsed().as_secs_f64(),
        p.out.display()
    );
    Ok(table)
}

/// Runs `cargo xtask demo` or `cargo xtask reproduce`.
pub fn run(args: &PipelineArgs, size: Size) -> Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::project_root().join("results").join(size.name()));
    let mut eval = EvalArgs::new(out.clone());
    eval.trials = size.trials();
    eval.seed = args.seed;
    let table = run_pipeline(&Pipeline {
        out,
        samples_per_task: size.samples_per_task(),
        block_samples: None,
        quick: size == Size::Demo,
        eval,
        threads: args.threads,
        quiet: false,
    })?;
    membrane_output::outln!("{table}");
    Ok(())
}
