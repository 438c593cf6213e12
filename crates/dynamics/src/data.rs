//! The training struct: transitions `(s_t, z, a_t, s_t+1)` as flat f32 arrays, one row per
//! transition, plus the tools' model points. Readers of recorded data sets convert into this.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{ACTION_DIM, Error, MAP_LEN, POSE_DIM, Result, TOOL_POSE_DIM, WRENCH_DIM};

/// A tool's model points in its tool frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolCloud {
    /// The tool's name.
    pub name: String,
    /// Points on the tool surface, tool frame, metres.
    pub points_tool: Vec<[f32; 3]>,
}

impl ToolCloud {
    /// Checks that the cloud is non-empty and finite.
    pub fn validate(&self) -> Result<()> {
        let err = |reason: &str| Error::ToolCloud {
            tool: self.name.clone(),
            reason: reason.to_string(),
        };
        if self.points_tool.is_empty() {
            return Err(err("no points"));
        }
        if self.points_tool.iter().flatten().any(|v| !v.is_finite()) {
            return Err(err("non-finite coordinate"));
        }
        Ok(())
    }
}

/// Transitions of one task, flat row-major arrays (row `i` is transition `i`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    /// The tools referenced by [`Transitions::tool`].
    pub tools: Vec<ToolCloud>,
    /// Index into `tools` per transition.
    pub tool: Vec<u32>,
    /// Episode id per transition.
    pub episode: Vec<u32>,
    /// Step index within the episode per transition (`t`).
    pub step: Vec<u32>,
    /// Pooled deformation maps at t, `n x 1000`, metres, layout `[side][row][col]`.
    pub maps_t: Vec<f32>,
    /// Pooled deformation maps at t+1.
    pub maps_next: Vec<f32>,
    /// Wrench at t, `n x 6` (N, N m).
    pub wrench_t: Vec<f32>,
    /// Wrench at t+1.
    pub wrench_next: Vec<f32>,
    /// Grasp pose at t, `n x 6` (position + axis-angle, world frame).
    pub pose_t: Vec<f32>,
    /// Grasp pose at t+1.
    pub pose_next: Vec<f32>,
    /// Action `n x 4` (`[grasp width, dy, dz, dphi]`).
    pub action: Vec<f32>,
    /// The observation model's in-hand tool pose estimate at t, `n x 3` (y, z, theta).
    pub tool_pose_t: Vec<f32>,
    /// The same at t+1.
    pub tool_pose_next: Vec<f32>,
}

impl Transitions {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.tool.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.tool.is_empty()
    }

    /// Checks every array's length, tool indices, tool clouds and finiteness.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let arrays: [(&str, &[f32], usize); 9] = [
            ("maps_t", &self.maps_t, MAP_LEN),
            ("maps_next", &self.maps_next, MAP_LEN),
            ("wrench_t", &self.wrench_t, WRENCH_DIM),
            ("wrench_next", &self.wrench_next, WRENCH_DIM),
            ("pose_t", &self.pose_t, POSE_DIM),
            ("pose_next", &self.pose_next, POSE_DIM),
            ("action", &self.action, ACTION_DIM),
            ("tool_pose_t", &self.tool_pose_t, TOOL_POSE_DIM),
            ("tool_pose_next", &self.tool_pose_next, TOOL_POSE_DIM),
        ];
        for (name, a, dim) in arrays {
            if a.len() != n * dim {
                return Err(Error::Dataset {
                    reason: format!("{name} has {} values, expected {n} x {dim}", a.len()),
                });
            }
            if let Some(i) = a.iter().position(|v| !v.is_finite()) {
                return Err(Error::Dataset {
                    reason: format!("{name}: non-finite value in transition {}", i / dim),
                });
            }
        }
        if self.episode.len() != n || self.step.len() != n {
            return Err(Error::Dataset {
                reason: format!(
                    "episode/step ids: {} and {} for {n} transitions",
                    self.episode.len(),
                    self.step.len()
                ),
            });
        }
        if let Some(i) = self
            .tool
            .iter()
            .position(|&t| t as usize >= self.tools.len())
        {
            return Err(Error::Dataset {
                reason: format!(
                    "transition {i} names tool {} of {}",
                    self.tool[i],
                    self.tools.len()
                ),
            });
        }
        for t in &self.tools {
            t.validate()?;
        }
        Ok(())
    }

    /// The rows `idx` as a new set (same tools).
    pub fn subset(&self, idx: &[usize]) -> Self {
        fn rows(a: &[f32], dim: usize, idx: &[usize]) -> Vec<f32> {
            let mut out = Vec::with_capacity(idx.len() * dim);
            for &i in idx {
                out.extend_from_slice(&a[i * dim..(i + 1) * dim]);
            }
            out
        }
        Self {
            tools: self.tools.clone(),
            tool: idx.iter().map(|&i| self.tool[i]).collect(),
            episode: idx.iter().map(|&i| self.episode[i]).collect(),
            step: idx.iter().map(|&i| self.step[i]).collect(),
            maps_t: rows(&self.maps_t, MAP_LEN, idx),
            maps_next: rows(&self.maps_next, MAP_LEN, idx),
            wrench_t: rows(&self.wrench_t, WRENCH_DIM, idx),
            wrench_next: rows(&self.wrench_next, WRENCH_DIM, idx),
            pose_t: rows(&self.pose_t, POSE_DIM, idx),
            pose_next: rows(&self.pose_next, POSE_DIM, idx),
            action: rows(&self.action, ACTION_DIM, idx),
            tool_pose_t: rows(&self.tool_pose_t, TOOL_POSE_DIM, idx),
            tool_pose_next: rows(&self.tool_pose_next, TOOL_POSE_DIM, idx),
        }
    }

    /// Appends another set (its tools are merged by name).
    pub fn append(&mut self, other: &Self) {
        let remap: Vec<u32> = other
            .tools
            .iter()
            .map(|t| match self.tools.iter().position(|s| s.name == t.name) {
                Some(i) => i as u32,
                None => {
                    self.tools.push(t.clone());
                    (self.tools.len() - 1) as u32
                }
            })
            .collect();
        let episode_offset = self.episode.iter().max().map_or(0, |e| e + 1);
        self.tool
            .extend(other.tool.iter().map(|&t| remap[t as usize]));
        self.episode
            .extend(other.episode.iter().map(|e| e + episode_offset));
        self.step.extend_from_slice(&other.step);
        self.maps_t.extend_from_slice(&other.maps_t);
        self.maps_next.extend_from_slice(&other.maps_next);
        self.wrench_t.extend_from_slice(&other.wrench_t);
        self.wrench_next.extend_from_slice(&other.wrench_next);
        self.pose_t.extend_from_slice(&other.pose_t);
        self.pose_next.extend_from_slice(&other.pose_next);
        self.action.extend_from_slice(&other.action);
        self.tool_pose_t.extend_from_slice(&other.tool_pose_t);
        self.tool_pose_next.extend_from_slice(&other.tool_pose_next);
    }

    /// A 64-bit FNV-1a hash of every array and tool, hex: recorded in checkpoints so a model
    /// names the data it was trained on.
    pub fn hash_hex(&self) -> String {
        let mut h = membrane_core::hash::Fnv1a64::new();
        let mut eat = |bytes: &[u8]| h.write(bytes);
        for t in &self.tools {
            eat(t.name.as_bytes());
            for p in &t.points_tool {
                for v in p {
                    eat(&v.to_le_bytes());
                }
            }
        }
        for ids in [&self.tool, &self.episode, &self.step] {
            for v in ids.iter() {
                eat(&v.to_le_bytes());
            }
        }
        for a in [
            &self.maps_t,
            &self.maps_next,
            &self.wrench_t,
            &self.wrench_next,
            &self.pose_t,
            &self.pose_next,
            &self.action,
            &self.tool_pose_t,
            &self.tool_pose_next,
        ] {
            for v in a.iter() {
                eat(&v.to_le_bytes());
            }
        }
        format!("{:016x}", h.finish())
    }

    /// The seeded 80/20 split (`val_fraction` held out) by episode, so that held-out
    /// sequences exist for the horizon evaluation: episodes are shuffled with `seed` and moved
    /// to validation until it holds at least `val_fraction` of the transitions. With fewer than
    /// five episodes the split is over transitions instead. Returns `(train, val)` row indices,
    /// each sorted.
    pub fn split(&self, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
        let n = self.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut episodes: Vec<u32> = self.episode.clone();
        episodes.sort_unstable();
        episodes.dedup();
        let want = (val_fraction * n as f64).round() as usize;
        let mut is_val = vec![false; n];
        if episodes.len() >= 5 {
            episodes.shuffle(&mut rng);
            let mut count = 0;
            for e in episodes {
                if count >= want {
                    break;
                }
                for (i, v) in is_val.iter_mut().enumerate() {
                    if self.episode[i] == e {
                        *v = true;
                        count += 1;
                    }
                }
            }
        } else {
            let mut idx: Vec<usize> = (0..n).collect();
            idx.shuffle(&mut rng);
            for &i in idx.iter().take(want) {
                is_val[i] = true;
            }
        }
        let train = (0..n).filter(|&i| !is_val[i]).collect();
        let val = (0..n).filter(|&i| is_val[i]).collect();
        (train, val)
    }

    /// Chains of `len` consecutive transitions (same episode, steps `t, t+1, ...`) among the
    /// rows `rows`, as row indices; chains do not overlap.
    pub fn sequences(&self, rows: &[usize], len: usize) -> Vec<Vec<usize>> {
        let mut sorted = rows.to_vec();
        sorted.sort_by_key(|&i| (self.episode[i], self.step[i]));
        let mut out = Vec::new();
        let mut chain: Vec<usize> = Vec::new();
        for &i in &sorted {
            let continues = chain.last().is_some_and(|&p| {
                self.episode[p] == self.episode[i] && self.step[p] + 1 == self.step[i]
            });
            if !continues {
                chain.clear();
            }
            chain.push(i);
            if chain.len() == len {
                out.push(std::mem::take(&mut chain));
            }
        }
        out
    }
}

/// A seeded synthetic task whose one-step dynamics are exactly linear in a 15-d latent:
/// `z' = A z + B a`, `w = C z`, maps `= codec.decode(z)`, grasp poses from the robot
/// action model and tool poses that drift with the action. Used by tests and demos of the
/// training job; not a model of the bubbles.
pub fn synthetic_linear(
    codec: &crate::LinearCodec,
    episodes: usize,
    steps: usize,
    seed: u64,
) -> Transitions {
    use crate::LATENT_DIM as L;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut mat = |rows: usize, cols: usize, scale: f32| -> Vec<f32> {
        (0..rows * cols)
            .map(|_| rng.random_range(-scale..scale))
            .collect()
    };
    // A contraction (spectral radius below one) so long episodes stay bounded.
    let a = mat(L, L, 0.6 / (L as f32).sqrt());
    let b = mat(L, ACTION_DIM, 2.0);
    let c = mat(WRENCH_DIM, L, 3.0);
    let tools: Vec<ToolCloud> = (0..3)
        .map(|i| {
            let r = 0.008 + 0.004 * i as f32;
            let points_tool = (0..64)
                .map(|j| {
                    let phi = j as f32 * 0.7;
                    [r * phi.cos(), r * phi.sin(), -0.07 + 0.14 * j as f32 / 63.0]
                })
                .collect();
            ToolCloud {
                name: format!("synthetic-{i}"),
                points_tool,
            }
        })
        .collect();
    let mut out = Transitions {
        tools,
        ..Transitions::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut maps = vec![0.0f32; MAP_LEN];
    for e in 0..episodes {
        let tool = (e % 3) as u32;
        let mut z: Vec<f32> = (0..L).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut pose = [0.0f32, 0.0, 0.3, 0.0, 0.0, 0.0];
        let mut q = [0.0f32, 0.0, 0.0];
        for t in 0..steps {
            let act = [
                rng.random_range(0.01..0.04),
                rng.random_range(0.0..0.02),
                rng.random_range(-0.005..0.005),
                rng.random_range(-0.087..0.087),
            ];
            let mut z_next = vec![0.0f32; L];
            for i in 0..L {
                z_next[i] = (0..L).map(|j| a[i * L + j] * z[j]).sum::<f32>()
                    + (0..ACTION_DIM)
                        .map(|j| b[i * ACTION_DIM + j] * act[j])
                        .sum::<f32>();
            }
            let wrench = |z: &[f32]| -> Vec<f32> {
                (0..WRENCH_DIM)
                    .map(|i| (0..L).map(|j| c[i * L + j] * z[j]).sum::<f32>())
                    .collect()
            };
            let pose_next = crate::robot_model::next_grasp_pose_vector6(&pose, &act);
            let q_next = [
                q[0] + 0.1 * act[1],
                q[1] - 0.1 * act[2],
                q[2] + 0.5 * act[3],
            ];
            out.tool.push(tool);
            out.episode.push(e as u32);
            out.step.push(t as u32);
            codec.decode_into(&z, &mut maps);
            out.maps_t.extend_from_slice(&maps);
            codec.decode_into(&z_next, &mut maps);
            out.maps_next.extend_from_slice(&maps);
            out.wrench_t.extend(wrench(&z));
            out.wrench_next.extend(wrench(&z_next));
            out.pose_t.extend_from_slice(&pose);
            out.pose_next.extend_from_slice(&pose_next);
            out.action.extend_from_slice(&act);
            out.tool_pose_t.extend_from_slice(&q);
            out.tool_pose_next.extend_from_slice(&q_next);
            z = z_next;
            pose = pose_next;
            q = q_next;
        }
    }
    out
}
