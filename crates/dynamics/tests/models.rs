//! End-to-end tests of the learned models and baselines on small synthetic data.

use candle_core::Device;
use membrane_dynamics::checkpoint;
use membrane_dynamics::data::synthetic_linear;
use membrane_dynamics::eval::{EvalInput, horizon_errors, one_step};
use membrane_dynamics::pointnet::PretrainConfig;
use membrane_dynamics::shapes::procedural_set;
use membrane_dynamics::train::{Latents, TrainInput, TrainReport, encode_latents, train_model};
use membrane_dynamics::{
    DynamicsModel, Error, FixedModel, JacobianModel, LearnedDynamics, LearnedKind, LinearCodec,
    PointNet, PointNetConfig, StateKind, TrainConfig, Transitions,
};

fn tiny_pointnet() -> PointNet {
    let set = procedural_set(3, 32, 1).unwrap();
    let cfg = PretrainConfig {
        network: PointNetConfig {
            point_widths: vec![8, 16],
            feature_dim: 16,
            points: 32,
            scale_per_m: 10.0,
        },
        epochs: 2,
        batch_size: 8,
        ..PretrainConfig::default()
    };
    PointNet::pretrain(&set, &cfg, &Device::Cpu, |_, _| {})
        .unwrap()
        .0
}

struct Fixture {
    codec: LinearCodec,
    data: Transitions,
    latents: Latents,
    train: Vec<usize>,
    val: Vec<usize>,
    pointnet: PointNet,
}

fn fixture() -> Fixture {
    let codec = LinearCodec::random(3, 0.002, 0.001);
    let data = synthetic_linear(&codec, 20, 12, 5);
    let latents = encode_latents(&codec, &data, &Device::Cpu).unwrap();
    let (train, val) = data.split(0.2, 0);
    Fixture {
        codec,
        data,
        latents,
        train,
        val,
        pointnet: tiny_pointnet(),
    }
}

fn tiny_config(epochs: usize) -> TrainConfig {
    TrainConfig {
        hidden: vec![32, 32],
        epochs,
        batch_size: 32,
        patience: 1000,
        learning_rate: 3e-3,
        ..TrainConfig::default()
    }
}

fn train_input(f: &Fixture) -> TrainInput<'_> {
    TrainInput {
        data: &f.data,
        train: &f.train,
        val: &f.val,
        codec: Some(&f.codec),
        latents: Some(&f.latents),
        pointnet: &f.pointnet,
    }
}

fn train_report(f: &Fixture, kind: LearnedKind, cfg: &TrainConfig) -> TrainReport {
    train_model(kind, train_input(f), cfg, &Device::Cpu, &mut |_| {})
        .unwrap()
        .1
}

fn train(f: &Fixture, kind: LearnedKind, cfg: &TrainConfig) -> LearnedDynamics {
    train_model(kind, train_input(f), cfg, &Device::Cpu, &mut |_| {})
        .unwrap()
        .0
}

fn eval_input(f: &Fixture) -> EvalInput<'_> {
    EvalInput {
        data: &f.data,
        rows: &f.val,
        latents: Some(&f.latents),
        codec: Some(&f.codec),
    }
}

/// The batch contract: wrong lengths are errors that leave the output untouched, rows are
/// independent, K = 0 works.
fn check_contract(model: &mut dyn DynamicsModel, f: &Fixture) {
    model.set_tool(&f.data.tools[0]).unwrap();
    let sd = model.state_kind().state_dim();
    let k = 5;
    let state: Vec<f32> = (0..k * sd)
        .map(|i| ((i as f32) * 0.37).sin() * 0.1)
        .collect();
    let action: Vec<f32> = (0..k * 4).map(|i| 0.01 + 0.002 * (i % 4) as f32).collect();
    let mut next = vec![f32::NAN; k * sd];
    model.predict(&state, &action, &mut next).unwrap();
    assert!(next.iter().all(|v| v.is_finite()), "{}", model.name());
    for r in 0..k {
        let mut one = vec![0.0; sd];
        model
            .predict(
                &state[r * sd..(r + 1) * sd],
                &action[r * 4..(r + 1) * 4],
                &mut one,
            )
            .unwrap();
        // The same function of the row; the blocked GEMM may round a lone row differently.
        for (a, b) in one.iter().zip(&next[r * sd..(r + 1) * sd]) {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                "{} row {r}: {a} vs {b}",
                model.name()
            );
        }
    }
    let mut untouched = vec![7.0f32; k * sd];
    for (s, a) in [(&state[1..], &action[..]), (&state[..], &action[1..])] {
        let e = model.predict(s, a, &mut untouched).unwrap_err();
        assert!(matches!(e, Error::BatchShape { .. }), "{e}");
    }
    let e = model
        .predict(&state, &action, &mut untouched[1..])
        .unwrap_err();
    assert!(matches!(e, Error::BatchShape { .. }));
    assert!(untouched.iter().all(|&v| v == 7.0));
    model.predict(&[], &[], &mut []).unwrap();
}

#[test]
fn every_model_fits_the_contract_and_the_learned_ones_beat_fixed() {
    let f = fixture();
    let cfg = tiny_config(150);
    let mut bubble = train(&f, LearnedKind::BubbleDynamics, &cfg);
    let mut linear = train(&f, LearnedKind::Linear, &cfg);
    let mut object = train(&f, LearnedKind::ObjectPose, &cfg);
    let mut fixed = FixedModel::new(StateKind::Latent);
    let fixed_err = one_step(&mut fixed, eval_input(&f))
        .unwrap()
        .map_mse_m2
        .unwrap();
    let lin_err = one_step(&mut linear, eval_input(&f))
        .unwrap()
        .map_mse_m2
        .unwrap();
    let bub_err = one_step(&mut bubble, eval_input(&f))
        .unwrap()
        .map_mse_m2
        .unwrap();
    // The system is linear in the latent: the linear model fits it almost exactly, the MLP
    // well, and both far better than assuming no change.
    assert!(
        lin_err < 0.1 * fixed_err,
        "linear {lin_err} fixed {fixed_err}"
    );
    assert!(
        bub_err < 0.5 * fixed_err,
        "bubble {bub_err} fixed {fixed_err}"
    );
    // The tool poses drift with the action: the learned object-pose model predicts them
    // better than keeping the pose fixed.
    let obj_err = one_step(&mut object, eval_input(&f))
        .unwrap()
        .pose_loss_m2
        .unwrap();
    let mut fixed_pose = FixedModel::new(StateKind::ToolPose);
    let fixed_pose_err = one_step(&mut fixed_pose, eval_input(&f))
        .unwrap()
        .pose_loss_m2
        .unwrap();
    assert!(
        obj_err < 0.5 * fixed_pose_err,
        "object pose {obj_err} fixed {fixed_pose_err}"
    );
    // The latent models' pose readout learns the same drift (linear in the action here): far
    // better than the latent fixed model, which keeps the pose.
    let readout =
        |m: &mut dyn DynamicsModel| one_step(m, eval_input(&f)).unwrap().pose_loss_m2.unwrap();
    let fixed_readout = readout(&mut fixed);
    assert!((fixed_readout - fixed_pose_err).abs() <= 1e-9 * fixed_pose_err.max(1e-30));
    let (lin_readout, bub_readout) = (readout(&mut linear), readout(&mut bubble));
    assert!(
        lin_readout < 0.1 * fixed_readout,
        "linear readout {lin_readout} fixed {fixed_readout}"
    );
    assert!(
        bub_readout < 0.5 * fixed_readout,
        "bubble readout {bub_readout} fixed {fixed_readout}"
    );
    let mut jac = JacobianModel::default();
    let jac_err = one_step(&mut jac, eval_input(&f)).unwrap();
    assert!(jac_err.pose_loss_m2.unwrap().is_finite());
    let h = horizon_errors(&mut linear, eval_input(&f), 3).unwrap();
    assert_eq!(h.len(), 3);
    assert!(
        h.iter()
            .all(|e| e.samples > 0 && e.map_mse_m2.unwrap().is_finite())
    );

    let mut models: Vec<Box<dyn DynamicsModel>> = vec![
        Box::new(bubble),
        Box::new(linear),
        Box::new(object),
        Box::new(fixed),
        Box::new(fixed_pose),
        Box::new(jac),
    ];
    for m in &mut models {
        check_contract(m.as_mut(), &f);
    }
}

#[test]
fn learned_model_needs_a_tool() {
    let f = fixture();
    let mut m = train(&f, LearnedKind::Linear, &tiny_config(1));
    let e = m
        .predict(&[0.0; 30], &[0.0; 4], &mut [0.0; 30])
        .unwrap_err();
    assert!(matches!(e, Error::NoTool { .. }), "{e}");
}

#[test]
fn checkpoint_round_trip_and_errors() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let mut a = train(&f, LearnedKind::BubbleDynamics, &tiny_config(2));
    let path = dir.path().join("bubble-dynamics.safetensors");
    checkpoint::save(&a, &path).unwrap();
    let mut b = checkpoint::load(&path, Some(LearnedKind::BubbleDynamics)).unwrap();
    let (mut pa, mut pb) = (vec![0.0; 30 * 3], vec![1.0; 30 * 3]);
    let state: Vec<f32> = (0..90).map(|i| (i as f32 * 0.1).cos()).collect();
    let action = [
        0.02, 0.01, 0.0, 0.05, 0.03, 0.0, 0.001, -0.02, 0.01, 0.02, -0.004, 0.0,
    ];
    for m in [&mut a, &mut b] {
        m.set_tool(&f.data.tools[1]).unwrap();
    }
    a.predict(&state, &action, &mut pa).unwrap();
    b.predict(&state, &action, &mut pb).unwrap();
    assert_eq!(pa, pb);
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.grasp_frame(), b.grasp_frame());

    // Another model kind.
    let e = checkpoint::load(&path, Some(LearnedKind::Linear))
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected linear"), "{e}");
    // Weights of another architecture under this config.
    let lin = train(&f, LearnedKind::Linear, &tiny_config(1));
    let lin_path = dir.path().join("linear.safetensors");
    checkpoint::save(&lin, &lin_path).unwrap();
    std::fs::copy(&lin_path, &path).unwrap();
    let e = checkpoint::load(&path, None).unwrap_err().to_string();
    assert!(
        e.contains("tensor net.0.bias missing") || e.contains("shape"),
        "{e}"
    );
    // A truncated file.
    let bytes = std::fs::read(&lin_path).unwrap();
    std::fs::write(&lin_path, &bytes[..bytes.len() / 2]).unwrap();
    let e = checkpoint::load(&lin_path, None).unwrap_err().to_string();
    assert!(
        e.contains("linear.safetensors") && e.contains("truncated"),
        "{e}"
    );
    // A config that does not describe its kind.
    let json = checkpoint::config_path(&lin_path);
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replace("\"input_dim\": 44", "\"input_dim\": 40");
    std::fs::write(&json, text).unwrap();
    let e = checkpoint::load(&lin_path, None).unwrap_err().to_string();
    assert!(e.contains("architecture"), "{e}");
}

#[test]
fn pointnet_stays_frozen_and_the_head_trains() {
    let f = fixture();
    let before = f.pointnet.parameter_values().unwrap();
    let m1 = train(&f, LearnedKind::BubbleDynamics, &tiny_config(1));
    let m3 = train(&f, LearnedKind::BubbleDynamics, &tiny_config(3));
    assert_eq!(m3.pointnet().parameter_values().unwrap(), before);
    assert_eq!(f.pointnet.parameter_values().unwrap(), before);
    let tool = &f.data.tools[0];
    assert_ne!(m1.embed(tool).unwrap(), m3.embed(tool).unwrap());
    // The feature itself does not move.
    assert_eq!(
        m1.pointnet().features(tool).unwrap(),
        m3.pointnet().features(tool).unwrap()
    );
}

#[test]
fn multi_step_loss_trains() {
    let f = fixture();
    let cfg = TrainConfig {
        multi_step: 3,
        // From a random start, so that there is a loss to reduce.
        least_squares_init: false,
        ..tiny_config(3)
    };
    let report = train_report(&f, LearnedKind::Linear, &cfg);
    assert_eq!(report.epochs.len(), 3);
    assert!(report.epochs[2].train_loss < report.epochs[0].train_loss);
}

#[test]
fn the_least_squares_start_puts_the_linear_model_near_its_fit() {
    // The synthetic system is linear in the latent: after one epoch, the linear model started
    // at the least-squares fit is far closer to it than one started at a random matrix. (Not
    // at the fit itself: Adam's first steps are about the learning rate whatever the
    // gradient, so they move an exact fit.)
    let f = fixture();
    let map_mse = |least_squares_init: bool| {
        let cfg = TrainConfig {
            least_squares_init,
            ..tiny_config(1)
        };
        train_report(&f, LearnedKind::Linear, &cfg)
            .best
            .map_mse_m2
            .unwrap()
    };
    let (fit, random) = (map_mse(true), map_mse(false));
    assert!(fit < 0.2 * random, "least squares {fit}, random {random}");
    // And it already predicts far better than assuming no change.
    let fixed = one_step(&mut FixedModel::new(StateKind::Latent), eval_input(&f))
        .unwrap()
        .map_mse_m2
        .unwrap();
    assert!(fit < 0.01 * fixed, "least squares {fit}, fixed {fixed}");
}

#[test]
fn an_ensemble_predicts_its_members_mean_and_keeps_the_contract() {
    use membrane_dynamics::EnsembleDynamics;
    let f = fixture();
    for kind in [LearnedKind::BubbleDynamics, LearnedKind::ObjectPose] {
        let members: Vec<LearnedDynamics> = (0..3)
            .map(|seed| {
                train(
                    &f,
                    kind,
                    &TrainConfig {
                        seed,
                        ..tiny_config(3)
                    },
                )
            })
            .collect();
        let mut ensemble = EnsembleDynamics::new(members.clone()).unwrap();
        assert_eq!(ensemble.name(), kind.name());
        check_contract(&mut ensemble, &f);
        let sd = ensemble.state_kind().state_dim();
        let k = 4;
        let state: Vec<f32> = (0..k * sd)
            .map(|i| ((i as f32) * 0.21).cos() * 0.1)
            .collect();
        let action: Vec<f32> = (0..k * 4).map(|i| 0.003 * (i % 4) as f32).collect();
        let mut mean = vec![0.0f32; k * sd];
        let mut differ = false;
        for mut m in members {
            m.set_tool(&f.data.tools[0]).unwrap();
            let mut one = vec![0.0; k * sd];
            m.predict(&state, &action, &mut one).unwrap();
            differ |= one.iter().zip(&mean).any(|(a, b)| (a - b).abs() > 1e-6);
            for (s, v) in mean.iter_mut().zip(&one) {
                *s += v / 3.0;
            }
        }
        assert!(differ, "{kind:?}: the members differ");
        let mut got = vec![0.0; k * sd];
        ensemble.predict(&state, &action, &mut got).unwrap();
        for (i, (g, m)) in got.iter().zip(&mean).enumerate() {
            assert!(
                (g - m).abs() < 1e-5 * (1.0 + m.abs()),
                "{kind:?} [{i}]: {g} against {m}"
            );
        }
    }
    // Members of two kinds, or none, are refused.
    let mixed = vec![
        train(&f, LearnedKind::BubbleDynamics, &tiny_config(1)),
        train(&f, LearnedKind::Linear, &tiny_config(1)),
    ];
    assert!(EnsembleDynamics::new(mixed).is_err());
    assert!(EnsembleDynamics::new(Vec::new()).is_err());
}
