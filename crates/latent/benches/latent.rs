#![allow(missing_docs)] // criterion_group! defines undocumented functions
//! `cargo bench -p membrane-latent --bench latent`: one training epoch (3200 maps, batch 64)
//! of the shipped model, one training step of each width choice, and the controller's decode of
//! 200 latents (K = 100 x T = 2) for each width choice.

use candle_core::{Device, ModuleT, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use criterion::{Criterion, criterion_group, criterion_main};
use membrane_latent::checkpoint::Normalisation;
use membrane_latent::{
    Architecture, Autoencoder, Codec, LATENT_DIM, MAP_LEN, Workspace, synthetic,
};
use std::hint::black_box;
use std::time::Duration;

fn choices() -> Vec<(&'static str, Architecture)> {
    vec![
        ("compact8", Architecture::compact(8)),
        ("compact12", Architecture::compact(12)),
        ("compact16", Architecture::compact(16)),
        ("paper", Architecture::paper()),
    ]
}

fn step(model: &Autoencoder, opt: &mut AdamW, x: &Tensor) {
    let y = model.forward_t(x, true).unwrap();
    let loss = (y - x).unwrap().sqr().unwrap().mean_all().unwrap();
    opt.backward_step(&loss).unwrap();
}

fn optimiser(model: &Autoencoder) -> AdamW {
    let params = ParamsAdamW {
        weight_decay: 0.0,
        ..ParamsAdamW::default()
    };
    AdamW::new(model.varmap().all_vars(), params).unwrap()
}

fn training(c: &mut Criterion) {
    let dev = Device::Cpu;
    let maps = synthetic::imprint_maps(3200, 1);
    let norm = Normalisation::from_maps(&maps);
    let maps: Vec<f32> = maps
        .iter()
        .map(|v| (v - norm.mean_m) / norm.std_m)
        .collect();
    let batches: Vec<Tensor> = maps
        .chunks(64 * MAP_LEN)
        .map(|b| Tensor::from_slice(b, (b.len() / MAP_LEN, 2, 20, 25), &dev).unwrap())
        .collect();
    let mut group = c.benchmark_group("train");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    let model = Autoencoder::new(&Architecture::shipped(), 0, &dev).unwrap();
    let mut opt = optimiser(&model);
    group.bench_function("epoch_3200_maps_shipped", |b| {
        b.iter(|| {
            for x in &batches {
                step(&model, &mut opt, x);
            }
        })
    });
    for (name, arch) in choices() {
        let model = Autoencoder::new(&arch, 0, &dev).unwrap();
        let mut opt = optimiser(&model);
        group.bench_function(format!("step_batch64_{name}"), |b| {
            b.iter(|| step(&model, &mut opt, &batches[0]))
        });
    }
    group.finish();
}

fn decoding(c: &mut Criterion) {
    let dev = Device::Cpu;
    let mut group = c.benchmark_group("decode");
    let latents: Vec<f32> = (0..200 * LATENT_DIM)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    for (name, arch) in choices() {
        let model = Autoencoder::new(&arch, 0, &dev).unwrap();
        let codec = Codec::new(
            &model,
            Normalisation {
                mean_m: 1e-3,
                std_m: 2e-3,
            },
        )
        .unwrap();
        let mut ws = Workspace::new();
        let mut out = vec![0.0f32; 200 * MAP_LEN];
        group.bench_function(format!("codec_200_{name}"), |b| {
            b.iter(|| {
                codec
                    .decode_into(black_box(&latents), &mut out, &mut ws)
                    .unwrap()
            })
        });
        if name == "compact12" {
            let z = Tensor::from_slice(&latents, (200, LATENT_DIM), &dev).unwrap();
            group.bench_function(format!("candle_model_200_{name}"), |b| {
                b.iter(|| model.decoder().forward_t(black_box(&z), false).unwrap())
            });
            let maps = synthetic::imprint_maps(1, 2);
            let mut zz = vec![0.0f32; LATENT_DIM];
            group.bench_function(format!("codec_encode_1_{name}"), |b| {
                b.iter(|| {
                    codec
                        .encode_into(black_box(&maps), &mut zz, &mut ws)
                        .unwrap()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, decoding, training);
criterion_main!(benches);
