//! Trains each width choice on the same maps and times its decode of 200 latents:
//!
//!     cargo run --release -p membrane-latent --example width_sweep -- [--maps 4000]
//!         [--max-epochs 150] [--arch compact8 compact12 compact16 paper] [--out DIR]
//!
//! The maps are the seeded synthetic imprints of `membrane_latent::synthetic` (seed 0) until a
//! recorded dataset is given to `cargo xtask train`. Prints one JSON line per architecture:
//! validation MSE (normalised and in m^2), the kept epoch, epochs run, training wall time,
//! mean epoch time, decode MACs and the median decode time of 200 latents.

use std::time::Instant;

use anyhow::{Result, bail};
use candle_core::Device;
use membrane_latent::{
    Architecture, Codec, LATENT_DIM, MAP_LEN, TrainConfig, Workspace, synthetic,
    train_with_progress,
};

fn arch(name: &str) -> Result<Architecture> {
    if name == "paper" {
        return Ok(Architecture::paper());
    }
    match name.strip_prefix("compact").map(str::parse::<usize>) {
        Some(Ok(w)) => Ok(Architecture::compact(w)),
        _ => bail!("unknown architecture {name} (paper, compactN)"),
    }
}

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Synthetic maps to train on.
    #[arg(long = "maps", default_value_t = 4000)]
    n_maps: usize,
    /// Epoch budget of each training.
    #[arg(long, default_value_t = 150)]
    max_epochs: usize,
    /// Architectures: `paper` or `compactN` (default compact8 compact12 compact16).
    #[arg(long = "arch", num_args = 1..)]
    names: Vec<String>,
    /// Write each training's CSV and checkpoint here.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}

fn run() -> Result<()> {
    let Args {
        n_maps,
        max_epochs,
        mut names,
        out,
    } = <Args as clap::Parser>::parse();
    if names.is_empty() {
        names = ["compact8", "compact12", "compact16"]
            .map(String::from)
            .to_vec();
    }
    let maps = synthetic::imprint_maps(n_maps, 0);
    let latents: Vec<f32> = (0..200 * LATENT_DIM)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    for name in names {
        let architecture = arch(&name)?;
        let config = TrainConfig {
            architecture: architecture.clone(),
            max_epochs,
            ..TrainConfig::default()
        };
        let report = train_with_progress(&maps, &config, &Device::Cpu, &mut |p| {
            if let Some(val) = p.val_mse {
                eprintln!(
                    "{name}: epoch {} train {:.4e} val {val:.4e}",
                    p.epoch, p.train_mse
                );
            }
        })?;
        if let Some(dir) = &out {
            std::fs::create_dir_all(dir)?;
            report.write_csv(&dir.join(format!("{name}.csv")))?;
            report.save_checkpoint(&dir.join(format!("{name}.safetensors")))?;
        }
        let codec = Codec::new(&report.model, report.config.normalisation)?;
        let mut ws = Workspace::new();
        let mut decoded = vec![0.0f32; 200 * MAP_LEN];
        codec.decode_into(&latents, &mut decoded, &mut ws)?;
        let mut times: Vec<f64> = (0..101)
            .map(|_| {
                let t0 = Instant::now();
                codec
                    .decode_into(&latents, &mut decoded, &mut ws)
                    .map(|_| t0.elapsed().as_secs_f64() * 1e3)
            })
            .collect::<Result<_, _>>()?;
        times.sort_by(f64::total_cmp);
        let best = report.best();
        let mean_epoch_s =
            report.epochs.iter().map(|e| e.seconds).sum::<f64>() / report.epochs.len() as f64;
        // Training steps only, the first epoch left out when there are more (as the PyTorch
        // script does).
        let timed = if report.epochs.len() > 1 {
            &report.epochs[1..]
        } else {
            &report.epochs[..]
        };
        let train_epoch_s = timed.iter().map(|e| e.train_seconds).sum::<f64>() / timed.len() as f64;
        membrane_output::outln!(
            "{}",
            serde_json::json!({
                "arch": name,
                "val_mse": best.val_mse,
                "val_map_mse_m2": best.val_map_mse_m2,
                "val_map_rmse_mm": best.val_map_mse_m2.sqrt() * 1e3,
                "best_epoch": best.epoch,
                "epochs_run": report.epochs.len(),
                "train_wall_s": report.wall_s,
                "mean_epoch_s": mean_epoch_s,
                "train_epoch_s": train_epoch_s,
                "decode_mmac_per_200": architecture.decode_macs()? as f64 * 200.0 / 1e6,
                "decode200_ms_median": times[50],
                "decode200_ms_min": times[0],
            })
        );
    }
    Ok(())
}
