//! Runs training steps of the autoencoder on synthetic maps, for profiling one step
//! (`valgrind --tool=callgrind target/release/examples/train_step -- --steps 3`).
//!
//!     cargo run --release -p membrane-latent --example train_step -- [--steps N] [--arch compact12|paper]

use std::time::Instant;

use candle_core::{Device, ModuleT, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use membrane_latent::checkpoint::Normalisation;
use membrane_latent::{Architecture, Autoencoder, MAP_LEN, synthetic};

fn main() -> anyhow::Result<()> {
    let mut steps = 3usize;
    let mut arch = Architecture::shipped();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--steps" => steps = args.next().unwrap_or_default().parse()?,
            "--arch" => {
                arch = match args.next().as_deref() {
                    Some("paper") => Architecture::paper(),
                    Some(s) if s.starts_with("compact") => {
                        Architecture::compact(s["compact".len()..].parse()?)
                    }
                    other => anyhow::bail!("unknown architecture {other:?}"),
                }
            }
            other => anyhow::bail!("unknown argument {other}"),
        }
    }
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
        println!(
            "step {i}: loss {:.6e}, {:.2} ms",
            loss.to_scalar::<f32>()?,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
    Ok(())
}
