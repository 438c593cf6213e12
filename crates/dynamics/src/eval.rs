//! Prediction errors of any [`DynamicsModel`] on held-out transitions, through the batched
//! interface: one step, and open-loop rollouts of 1..H steps on chains of consecutive
//! transitions (each rollout starts from the recorded state and feeds the model its own
//! predictions with the recorded actions).

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::codec::LatentCodec;
use crate::error::CandleContext;
use crate::object_pose::{PoseLossStats, object_pose_loss_stats};
use crate::train::Latents;
use crate::{
    ACTION_DIM, DynamicsModel, Error, LATENT_DIM, MAP_LEN, POSE_DIM, Result, StateKind,
    TOOL_POSE_DIM, Transitions, WRENCH_DIM,
};

/// Mean errors at one horizon.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepErrors {
    /// Steps ahead (1 = one-step).
    pub horizon: usize,
    /// Rollouts evaluated.
    pub samples: usize,
    /// MSE of the predicted vs encoded latent (latent models).
    pub latent_mse: Option<f64>,
    /// MSE of the decoded predicted maps vs the recorded maps, square metres (latent models).
    pub map_mse_m2: Option<f64>,
    /// Object-pose loss (eq. 1) of the predicted vs observed tool pose (the tool-pose models'
    /// state, the latent models' readout).
    pub pose_loss_m2: Option<f64>,
    /// MSE of the predicted wrench.
    pub wrench_mse: f64,
    /// MSE of the predicted grasp pose.
    pub grasp_pose_mse: f64,
}

/// What the evaluation reads.
#[derive(Clone, Copy)]
pub struct EvalInput<'a> {
    /// The transitions.
    pub data: &'a Transitions,
    /// The held-out rows.
    pub rows: &'a [usize],
    /// Latents of every row (latent models).
    pub latents: Option<&'a Latents>,
    /// The codec that decodes predicted latents (latent models).
    pub codec: Option<&'a dyn LatentCodec>,
}

/// Errors at horizons `1..=max_h`, each over the chains of `max_h` consecutive held-out
/// transitions (so every horizon sees the same rollouts; for `max_h = 1` every row).
pub fn horizon_errors(
    model: &mut dyn DynamicsModel,
    input: EvalInput<'_>,
    max_h: usize,
) -> Result<Vec<StepErrors>> {
    let data = input.data;
    let sk = model.state_kind();
    let (bd, sd) = (sk.block_dim(), sk.state_dim());
    let latent = sk == StateKind::Latent;
    let latents = match (latent, input.latents, input.codec) {
        (true, Some(l), Some(_)) => Some(l),
        (true, _, _) => {
            return Err(Error::Dataset {
                reason: format!("{} needs latents and a codec to be evaluated", model.name()),
            });
        }
        _ => None,
    };
    let chains = data.sequences(input.rows, max_h.max(1));
    let mut sums = vec![[0.0f64; 5]; max_h];
    let mut count = 0usize;
    for tool in 0..data.tools.len() {
        let group: Vec<&Vec<usize>> = chains
            .iter()
            .filter(|c| data.tool[c[0]] as usize == tool)
            .collect();
        if group.is_empty() {
            continue;
        }
        model.set_tool(&data.tools[tool])?;
        let stats = PoseLossStats::of(&data.tools[tool].points_tool);
        let k = group.len();
        count += k;
        let q_at = sk.tool_pose_at();
        let mut state = vec![0.0f32; k * sd];
        for (s, c) in state.chunks_exact_mut(sd).zip(&group) {
            let r = c[0];
            if let Some(l) = latents {
                s[..LATENT_DIM].copy_from_slice(&l.t[r * LATENT_DIM..(r + 1) * LATENT_DIM]);
            }
            s[q_at..q_at + TOOL_POSE_DIM].copy_from_slice(&data.tool_pose_t[r * 3..r * 3 + 3]);
            s[bd..bd + WRENCH_DIM].copy_from_slice(&data.wrench_t[r * 6..r * 6 + 6]);
            s[bd + WRENCH_DIM..].copy_from_slice(&data.pose_t[r * 6..r * 6 + 6]);
        }
        let mut next = vec![0.0f32; k * sd];
        let mut action = vec![0.0f32; k * ACTION_DIM];
        for (h, sum) in sums.iter_mut().enumerate() {
            for (a, c) in action.chunks_exact_mut(ACTION_DIM).zip(&group) {
                a.copy_from_slice(&data.action[c[h] * 4..c[h] * 4 + 4]);
            }
            model.predict(&state, &action, &mut next)?;
            let mut maps_err = 0.0f64;
            if let (Some(codec), true) = (input.codec, latent) {
                let z: Vec<f32> = next
                    .chunks_exact(sd)
                    .flat_map(|s| s[..LATENT_DIM].to_vec())
                    .collect();
                let zt = Tensor::from_vec(z, (k, LATENT_DIM), &Device::Cpu).ctx("latents")?;
                let maps = crate::nn::flat(&codec.decode(&zt).ctx("decoding predictions")?)?;
                for (m, c) in maps.chunks_exact(MAP_LEN).zip(&group) {
                    let r = c[h];
                    maps_err += m
                        .iter()
                        .zip(&data.maps_next[r * MAP_LEN..(r + 1) * MAP_LEN])
                        .map(|(a, b)| f64::from(a - b).powi(2))
                        .sum::<f64>()
                        / MAP_LEN as f64;
                }
            }
            for (s, c) in next.chunks_exact(sd).zip(&group) {
                let r = c[h];
                let latent_err = latents.map_or(0.0, |l| {
                    mse(
                        &s[..LATENT_DIM],
                        &l.next[r * LATENT_DIM..(r + 1) * LATENT_DIM],
                    )
                });
                let t = &data.tool_pose_next[r * TOOL_POSE_DIM..r * TOOL_POSE_DIM + 3];
                let pose_err = object_pose_loss_stats(
                    [s[q_at], s[q_at + 1], s[q_at + 2]],
                    [t[0], t[1], t[2]],
                    &stats,
                );
                sum[0] += latent_err;
                sum[4] += pose_err;
                sum[2] += mse(&s[bd..bd + WRENCH_DIM], &data.wrench_next[r * 6..r * 6 + 6]);
                sum[3] += mse(
                    &s[bd + WRENCH_DIM..],
                    &data.pose_next[r * POSE_DIM..(r + 1) * POSE_DIM],
                );
            }
            sum[1] += maps_err;
            std::mem::swap(&mut state, &mut next);
        }
    }
    let n = count.max(1) as f64;
    Ok(sums
        .iter()
        .enumerate()
        .map(|(h, s)| StepErrors {
            horizon: h + 1,
            samples: count,
            latent_mse: latent.then_some(s[0] / n),
            map_mse_m2: latent.then_some(s[1] / n),
            pose_loss_m2: Some(s[4] / n),
            wrench_mse: s[2] / n,
            grasp_pose_mse: s[3] / n,
        })
        .collect())
}

/// One-step errors over every held-out row.
pub fn one_step(model: &mut dyn DynamicsModel, input: EvalInput<'_>) -> Result<StepErrors> {
    let mut v = horizon_errors(model, input, 1)?;
    v.pop().ok_or_else(|| Error::Dataset {
        reason: "no evaluation rows".into(),
    })
}

fn mse(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        / a.len().max(1) as f64
}
