//! Runs training steps of the autoencoder on synthetic maps, for profiling one step
//! (`valgrind --tool=callgrind target/release/examples/train_step -- --steps 3`).
//!
//!     cargo run --release -p membrane-latent --example train_step -- [--steps N] [--arch compact12|paper]

use std::time::Instant;

use candle_core::{Device, ModuleT, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use membrane_latent::checkpoint::Normalisation;
use membrane_latent::{Architecture, Autoencoder, MAP_LEN, synthetic};

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Training steps to run.
    #[arg(long, default_value_t = 3)]
    steps: usize,
    /// The architecture: `paper` or `compactN` (default: the shipped one).
    #[arg(long)]
    arch: Option<String>,
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}

fn run() -> anyhow::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let steps = args.steps;
    let arch = match args.arch.as_deref() {
        None => Architecture::shipped(),
        Some("paper") => Architecture::paper(),
        Some(s) if s.starts_with("compact") => Architecture::compact(s["compact".len()..].parse()?),
        Some(other) => anyhow::bail!("unknown architecture {other:?} (paper, compactN)"),
    };
    let dev = Device::Cpu;
    let maps = synthetic::imprint_maps(64, 1);
    let norm = Normalisation::from_maps(&maps);
    let maps: Vec<f32> = maps
        .iter()
        .map(|v| (v - norm.mean_m) / norm.std_m)
        .collect();
    let x = Tensor::from_slice(&maps, (maps.len() / MAP_LEN, 2, 20, 25), &dev)?;
    let model = Autoencoder::new(&arch, 0, &dev)?;
    let params = ParamsAdamW {
        weight_decay: 0.0,
        ..ParamsAdamW::default()
    };
    let mut opt = AdamW::new(model.varmap().all_vars(), params)?;
    for i in 0..steps {
        let t0 = Instant::now();
        let y = model.forward_t(&x, true)?;
        let loss = (y - &x)?.sqr()?.mean_all()?;
        opt.backward_step(&loss)?;
        membrane_output::outln!(
            "step {i}: loss {:.6e}, {:.2} ms",
            loss.to_scalar::<f32>()?,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
    Ok(())
}
