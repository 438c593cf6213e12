#![allow(missing_docs)] // criterion_group! defines undocumented functions
//! `cargo bench -p membrane-dynamics --bench dynamics`: the controller's batched dynamics query,
//! K = 100 samples x T = 2 steps = 200 rows per call of each model at the paper's sizes
//! (membrane dynamics 44-200-200-30), and the control-step figure: the membrane dynamics query
//! plus the decode of the 200 predicted latents by the shipped autoencoder (budget 4 ms).

use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use membrane_dynamics::data::synthetic_linear;
use membrane_dynamics::pointnet::PretrainConfig;
use membrane_dynamics::shapes::procedural_set;
use membrane_dynamics::train::{TrainInput, encode_latents, train_model};
use membrane_dynamics::{
    DynamicsModel, FixedModel, JacobianModel, LATENT_DIM, LearnedKind, LinearCodec, MAP_LEN,
    PointNet, PointNetConfig, StateKind, TrainConfig,
};

fn bench(c: &mut Criterion) {
    let codec = LinearCodec::random(1, 0.002, 0.0);
    let data = synthetic_linear(&codec, 10, 10, 2);
    let latents = encode_latents(&codec, &data, &Device::Cpu).expect("latents");
    let (train, val) = data.split(0.2, 0);
    let set = procedural_set(2, 32, 1).expect("shapes");
    let pcfg = PretrainConfig {
        network: PointNetConfig {
            points: 32,
            ..PointNetConfig::default()
        },
        epochs: 1,
        ..PretrainConfig::default()
    };
    let pointnet = PointNet::pretrain(&set, &pcfg, &Device::Cpu, |_, _| {})
        .expect("pointnet")
        .0;
    let cfg = TrainConfig {
        epochs: 1,
        ..TrainConfig::default()
    };
    let mut models: Vec<Box<dyn DynamicsModel>> = Vec::new();
    for kind in LearnedKind::ALL {
        let input = TrainInput {
            data: &data,
            train: &train,
            val: &val,
            codec: Some(&codec),
            latents: Some(&latents),
            pointnet: &pointnet,
        };
        let m = train_model(kind, input, &cfg, &Device::Cpu, &mut |_| {})
            .expect("train")
            .0;
        models.push(Box::new(m));
    }
    models.push(Box::new(FixedModel::new(StateKind::Latent)));
    models.push(Box::new(JacobianModel::default()));
    let rows = 200;
    let mut group = c.benchmark_group("dynamics_query_200");
    for m in &mut models {
        m.set_tool(&data.tools[0]).expect("tool");
        let sd = m.state_kind().state_dim();
        let state: Vec<f32> = (0..rows * sd)
            .map(|i| ((i as f32) * 0.01).sin() * 0.1)
            .collect();
        let action: Vec<f32> = (0..rows * 4).map(|i| 0.01 * (i % 4) as f32).collect();
        let mut next = vec![0.0f32; rows * sd];
        let name = m.name().to_string();
        group.bench_function(name, |b| {
            b.iter(|| m.predict(&state, &action, &mut next).expect("predict"))
        });
    }
    group.finish();

    // Query + decode, as the controller runs them: the latent block of the 200 predictions
    // goes through the shipped decoder (weights do not change the cost).
    let ae = membrane_latent::Autoencoder::new(
        &membrane_latent::Architecture::shipped(),
        0,
        &Device::Cpu,
    )
    .expect("autoencoder");
    let dec = membrane_latent::Codec::new(&ae, membrane_latent::Normalisation::identity())
        .expect("codec");
    let mut ws = membrane_latent::Workspace::new();
    let bubble = &mut models[0];
    let sd = bubble.state_kind().state_dim();
    let state: Vec<f32> = (0..rows * sd)
        .map(|i| ((i as f32) * 0.01).sin() * 0.1)
        .collect();
    let action: Vec<f32> = (0..rows * 4).map(|i| 0.01 * (i % 4) as f32).collect();
    let mut next = vec![0.0f32; rows * sd];
    let mut latents = vec![0.0f32; rows * LATENT_DIM];
    let mut maps = vec![0.0f32; rows * MAP_LEN];
    let mut group = c.benchmark_group("control_step_200");
    group.bench_function("bubble_dynamics_query_and_shipped_decode", |b| {
        b.iter(|| {
            bubble.predict(&state, &action, &mut next).expect("predict");
            for (z, row) in latents
                .chunks_exact_mut(LATENT_DIM)
                .zip(next.chunks_exact(sd))
            {
                z.copy_from_slice(&row[..LATENT_DIM]);
            }
            dec.decode_into(&latents, &mut maps, &mut ws)
                .expect("decode");
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
