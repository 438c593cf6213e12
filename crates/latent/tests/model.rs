//! The autoencoder end to end: shapes, batch-norm statistics, the inference codec, checkpoints,
//! training on synthetic maps.

use anyhow::Result;
use candle_core::{Device, ModuleT, Tensor};
use membrane_latent::checkpoint::{self, CheckpointConfig, Normalisation};
use membrane_latent::{
    Architecture, Autoencoder, Codec, LATENT_DIM, MAP_LEN, TrainConfig, Workspace, synthetic, train,
};

/// A tiny model for debug-build tests.
fn tiny() -> Architecture {
    Architecture {
        encoder_channels: [4, 4, 4],
        encoder_strides: [1, 2, 2],
        decoder_channels: [4, 4],
        decoder_strides: [2, 2],
        kernel: 5,
        latent_dim: LATENT_DIM,
    }
}

fn maps_tensor(maps: &[f32]) -> Result<Tensor> {
    Ok(Tensor::from_slice(
        maps,
        (maps.len() / MAP_LEN, 2, 20, 25),
        &Device::Cpu,
    )?)
}

#[test]
fn shapes_end_to_end_for_every_preset() -> Result<()> {
    for arch in [
        tiny(),
        Architecture::shipped(),
        Architecture::compact(8),
        Architecture::paper(),
    ] {
        let model = Autoencoder::new(&arch, 1, &Device::Cpu)?;
        let x = maps_tensor(&synthetic::imprint_maps(3, 1))?;
        let z = model.encoder().forward_t(&x, false)?;
        assert_eq!(z.dims(), &[3, LATENT_DIM]);
        assert_eq!(
            model.decoder().forward_t(&z, false)?.dims(),
            &[3, 2, 20, 25]
        );
        assert_eq!(model.forward_t(&x, true)?.dims(), &[3, 2, 20, 25]);
    }
    Ok(())
}

#[test]
fn evaluation_mode_leaves_batch_norm_statistics_alone() -> Result<()> {
    let model = Autoencoder::new(&tiny(), 2, &Device::Cpu)?;
    let x = maps_tensor(&synthetic::imprint_maps(6, 2))?;
    let stats = |m: &Autoencoder| -> Result<Vec<Vec<f32>>> {
        let t = m.tensors()?;
        let mut out = Vec::new();
        for (k, v) in t {
            if k.contains("running_") {
                out.push(v.flatten_all()?.to_vec1::<f32>()?);
            }
        }
        Ok(out)
    };
    let before = stats(&model)?;
    assert_eq!(before.len(), 10, "five batch norms, two buffers each");
    let y1 = model.forward_t(&x, false)?;
    let y2 = model.forward_t(&x, false)?;
    assert_eq!(
        stats(&model)?,
        before,
        "evaluation mode moved the running statistics"
    );
    assert_eq!(
        y1.flatten_all()?.to_vec1::<f32>()?,
        y2.flatten_all()?.to_vec1::<f32>()?
    );
    model.forward_t(&x, true)?;
    assert_ne!(stats(&model)?, before, "training mode must move them");
    Ok(())
}

/// A model with non-trivial batch-norm statistics (a few training-mode passes).
fn warmed(arch: &Architecture, seed: u64) -> Result<Autoencoder> {
    let model = Autoencoder::new(arch, seed, &Device::Cpu)?;
    for i in 0..3 {
        model.forward_t(&maps_tensor(&synthetic::imprint_maps(8, 100 + i))?, true)?;
    }
    Ok(model)
}

#[test]
fn codec_matches_the_model_in_evaluation_mode() -> Result<()> {
    for arch in [tiny(), Architecture::shipped()] {
        let model = warmed(&arch, 3)?;
        let norm = Normalisation {
            mean_m: 1e-3,
            std_m: 2e-3,
        };
        let codec = Codec::new(&model, norm)?;
        let maps = synthetic::imprint_maps(21, 4); // more than one decode chunk, and a remainder
        let normalised: Vec<f32> = maps
            .iter()
            .map(|v| (v - norm.mean_m) / norm.std_m)
            .collect();
        let x = maps_tensor(&normalised)?;
        let z_ref = model.encoder().forward_t(&x, false)?;
        let y_ref = model.decoder().forward_t(&z_ref, false)?;
        let mut ws = Workspace::new();
        let mut z = vec![0.0; 21 * LATENT_DIM];
        codec.encode_into(&maps, &mut z, &mut ws)?;
        for (a, b) in z.iter().zip(z_ref.flatten_all()?.to_vec1::<f32>()?) {
            assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "latent {a} vs {b}");
        }
        let mut out = vec![0.0; 21 * MAP_LEN];
        codec.decode_into(&z_ref.flatten_all()?.to_vec1::<f32>()?, &mut out, &mut ws)?;
        for (a, b) in out.iter().zip(y_ref.flatten_all()?.to_vec1::<f32>()?) {
            let b_m = b * norm.std_m + norm.mean_m;
            assert!(
                (a - b_m).abs() < 1e-4 * norm.std_m * (1.0 + b.abs()),
                "map {a} vs {b_m}"
            );
        }
        // The tensor API in metres gives the same maps, and a gradient in the latent.
        let zv = candle_core::Var::from_tensor(&z_ref)?;
        let y_m = model.decode_metres(zv.as_tensor(), &norm)?;
        for (a, b) in out.iter().zip(y_m.flatten_all()?.to_vec1::<f32>()?) {
            assert!(
                (a - b).abs() < 1e-4 * norm.std_m * (1.0 + (b / norm.std_m).abs()),
                "{a} vs {b}"
            );
        }
        let grads = y_m.sqr()?.sum_all()?.backward()?;
        assert_eq!(grads.get(&zv).unwrap().dims(), &[21, LATENT_DIM]);
        let z_m = model.encode_metres(
            &Tensor::from_slice(&maps, (21, MAP_LEN), &Device::Cpu)?,
            &norm,
        )?;
        assert!(
            (z_m - &z_ref)?
                .abs()?
                .flatten_all()?
                .max(0)?
                .to_scalar::<f32>()?
                < 1e-4
        );
        assert!(codec.decode_into(&z[..14], &mut out, &mut ws).is_err());
        assert!(codec.decode_into(&z, &mut out[..10], &mut ws).is_err());
    }
    Ok(())
}

#[test]
fn checkpoint_round_trip_and_clear_errors() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("latent.safetensors");
    let model = warmed(&tiny(), 5)?;
    let config = CheckpointConfig::new(
        &tiny(),
        Normalisation {
            mean_m: 1e-3,
            std_m: 3e-3,
        },
        None,
    );
    checkpoint::save(&model, &config, &path)?;
    let (loaded, loaded_config) = checkpoint::load(&path, &Device::Cpu)?;
    assert_eq!(loaded_config, config);
    let x = maps_tensor(&synthetic::imprint_maps(4, 6))?;
    let a = model
        .forward_t(&x, false)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    let b = loaded
        .forward_t(&x, false)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    assert_eq!(a, b, "round trip must give identical outputs");

    // Asking for another architecture.
    let err =
        checkpoint::load_expecting(&path, &Architecture::shipped(), &Device::Cpu).unwrap_err();
    assert!(err.to_string().contains("architecture"), "{err}");
    // A config that claims another architecture than the weights hold.
    let json = std::fs::read_to_string(checkpoint::config_path(&path))?;
    let other = CheckpointConfig::new(&Architecture::compact(8), config.normalisation, None);
    std::fs::write(
        checkpoint::config_path(&path),
        serde_json::to_string(&other)?,
    )?;
    let err = checkpoint::load(&path, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("shape") && err.contains("latent.safetensors"),
        "{err}"
    );
    std::fs::write(checkpoint::config_path(&path), json)?;
    // A truncated weights file.
    let bytes = std::fs::read(&path)?;
    std::fs::write(&path, &bytes[..bytes.len() / 2])?;
    let err = checkpoint::load(&path, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("truncated or malformed"), "{err}");
    std::fs::write(&path, &bytes[..4])?;
    assert!(checkpoint::load(&path, &Device::Cpu).is_err());
    // A missing config.
    let err = checkpoint::load(&dir.path().join("none.safetensors"), &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains("none.json"), "{err}");
    Ok(())
}

#[test]
fn training_reduces_the_error_and_keeps_the_best_weights() -> Result<()> {
    let maps = synthetic::imprint_maps(96, 9);
    let config = TrainConfig {
        architecture: tiny(),
        max_epochs: 6,
        batch_size: 16,
        patience: 3,
        seed: 4,
        ..TrainConfig::default()
    };
    let report = train(&maps, &config, &Device::Cpu)?;
    assert_eq!(report.split, (77, 19));
    let first = report.epochs[0];
    let best = report.best();
    // Training reduced the error: the kept epoch validates better than the first, and the last
    // epoch trains better than the first.
    assert!(
        best.epoch > 1 && best.val_mse < first.val_mse,
        "best epoch {} val {} vs first {}",
        best.epoch,
        best.val_mse,
        first.val_mse
    );
    let last = *report.epochs.last().unwrap();
    assert!(
        last.train_mse < first.train_mse,
        "train {} -> {}",
        first.train_mse,
        last.train_mse
    );
    assert!(report.epochs.iter().all(|e| e.val_mse >= best.val_mse));
    // The returned model holds the best epoch's weights: its validation MSE is the best one.
    let t = report.config.training.clone().unwrap();
    assert_eq!(t.best_epoch, best.epoch);
    let norm = report.config.normalisation;
    let val: Vec<f32> = report
        .val_indices
        .iter()
        .flat_map(|&i| {
            maps[i * MAP_LEN..(i + 1) * MAP_LEN]
                .iter()
                .map(|v| (v - norm.mean_m) / norm.std_m)
        })
        .collect();
    let x = maps_tensor(&val)?;
    let mse = f64::from(
        (report.model.forward_t(&x, false)? - &x)?
            .sqr()?
            .mean_all()?
            .to_scalar::<f32>()?,
    );
    assert!(
        (mse - best.val_mse).abs() < 1e-4 * best.val_mse,
        "kept weights give {mse}, best epoch {}",
        best.val_mse
    );
    assert!(report.epochs.last().unwrap().train_mse < first.train_mse);
    // Deterministic.
    let again = train(&maps, &config, &Device::Cpu)?;
    assert_eq!(
        again.epochs.iter().map(|e| e.val_mse).collect::<Vec<_>>(),
        report.epochs.iter().map(|e| e.val_mse).collect::<Vec<_>>()
    );
    // Outputs.
    let dir = tempfile::tempdir()?;
    report.write_csv(&dir.path().join("latent.csv"))?;
    let csv = std::fs::read_to_string(dir.path().join("latent.csv"))?;
    assert_eq!(csv.lines().count(), report.epochs.len() + 1);
    // Bad inputs.
    assert!(train(&maps[..MAP_LEN * 3], &config, &Device::Cpu).is_err());
    let mut bad = maps.clone();
    bad[17] = f32::NAN;
    assert!(
        train(&bad, &config, &Device::Cpu)
            .unwrap_err()
            .to_string()
            .contains("index 17")
    );
    Ok(())
}
