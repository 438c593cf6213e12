//! The world's sensors: the wrist F/T sensor (true wrench, drift, bias, white noise) and the
//! two ToF cameras, their noise keyed on the world's state (see [`World::read_ft`]).

use super::World;
use crate::world::GRAVITY_M_PER_S2;
use membrane_core::Side;
use membrane_core::math::{Point3, Vector3};
use membrane_core::{DepthFrame, Wrench, WrenchSample};
use nalgebra::Vector6;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rand_xoshiro::SplitMix64;

/// The independent noise sources of the world's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NoiseStream {
    LeftCamera = 0,
    RightCamera = 1,
    Wrench = 2,
    /// The F/T drift's random walk (one step per change of state, not a read).
    Drift = 3,
}

impl NoiseStream {
    fn camera(side: Side) -> Self {
        match side {
            Side::Left => Self::LeftCamera,
            Side::Right => Self::RightCamera,
        }
    }
}

/// A wrench-shaped vector: `force` on the three force axes, `torque` on the torque axes.
fn per_axis(force: f64, torque: f64) -> [f64; 6] {
    [force, force, force, torque, torque, torque]
}

/// SplitMix64's output for state `x` (one step of [`SplitMix64`] seeded with `x`): a bijective
/// mix of 64 bits, to key the noise generators.
fn splitmix64(x: u64) -> u64 {
    SplitMix64::seed_from_u64(x).next_u64()
}

impl World {
    /// The noise-free wrench the hand exerts on the wrist, in the `ft_sensor` frame.
    pub fn true_wrench(&self) -> Wrench {
        let x_world_ft = self.x_world_grasp() * self.gripper.x_grasp_ft;
        let x_world_grasp = self.x_world_grasp();
        // The hand's weight (the config's mass) at the gripper URDF's centre of mass.
        let hand_w = Vector3::new(0.0, 0.0, -self.config.ft.hand_mass_kg * GRAVITY_M_PER_S2);
        let hand_com_w = x_world_grasp * Point3::from(self.gripper.hand_com_grasp_m);
        let mut force_w = hand_w;
        let mut torque_w = (hand_com_w.coords - x_world_ft.translation.vector).cross(&hand_w);
        if let Some(h) = &self.held {
            let f = &h.forces;
            let rot = self.x_world_cmd.rotation;
            let f_w = rot * Vector3::new(0.0, -f.membrane_c.x, -f.membrane_c.y);
            let p_w =
                self.x_world_cmd * Point3::new(0.0, f.membrane_point_c.x, f.membrane_point_c.y);
            let t_w = rot * Vector3::new(-f.membrane_torque_nm, 0.0, 0.0);
            force_w += f_w;
            torque_w += t_w + (p_w.coords - x_world_ft.translation.vector).cross(&f_w);
            // The surface pushing on the fingers: a force at the hand's origin plus its moment.
            let h_w = rot * Vector3::new(0.0, f.hand_env_c.x, f.hand_env_c.y);
            force_w += h_w;
            torque_w += rot * Vector3::new(f.hand_env_torque_nm, 0.0, 0.0)
                + (x_world_grasp.translation.vector - x_world_ft.translation.vector).cross(&h_w);
        }
        let r = x_world_ft.rotation.inverse();
        Wrench::new(r * force_w, r * torque_w)
    }

    /// One F/T sample: the true wrench plus the drifting bias and white noise, minus the bias
    /// captured by [`World::bias_ft`] or [`World::bias_ft_averaged`].
    ///
    /// The noise of a read is keyed on the world's state, not on a generator shared by every
    /// read: the `k`-th read of a sensor since the world last changed (an action, a move, a
    /// grasp or release, a reset) draws the same noise whoever reads and however many frames
    /// other sensors rendered meanwhile. So a process that reads the world at its own rate
    /// (the ROS 2 sim bridge publishes at 45 and 500 Hz) serves the episode a direct reader
    /// sees, sample for sample. The drift takes one random-walk step per change of state.
    pub fn read_ft(&mut self) -> WrenchSample {
        let ft = self.config.ft;
        let noise = per_axis(ft.force_noise_n, ft.torque_noise_nm);
        let mut rng = self.noise_rng(NoiseStream::Wrench);
        let mut v = self.true_wrench().to_vector6() + self.ft_drift - self.ft_bias;
        for (i, s) in noise.iter().enumerate() {
            let n: f64 = rng.sample(StandardNormal);
            v[i] += s * n;
        }
        self.ft_seq += 1;
        WrenchSample {
            frame_id: "ft_sensor".to_owned(),
            seq: self.ft_seq,
            stamp_sensor_ns: self.time_ns,
            stamp_host_ns: self.time_ns,
            wrench: Wrench::from_vector6(&v),
        }
    }

    /// Marks a change of the world's state: the sensors' read counts restart under a new
    /// noise key and the F/T drift takes one random-walk step.
    pub(super) fn state_changed(&mut self) {
        self.epoch += 1;
        self.reads = [0; 4];
        let ft = self.config.ft;
        let scale = per_axis(ft.force_drift_n, ft.torque_drift_nm);
        let mut rng = self.noise_rng(NoiseStream::Drift);
        for (i, s) in scale.iter().enumerate() {
            let n: f64 = rng.sample(StandardNormal);
            self.ft_drift[i] += s * n;
        }
    }

    /// The generator of the next read of `stream`: keyed on the seed, the state's count of
    /// changes, the stream and the read's index since the last change.
    fn noise_rng(&mut self, stream: NoiseStream) -> ChaCha8Rng {
        let s = stream as usize;
        let k = self.reads[s];
        self.reads[s] += 1;
        let mut h = splitmix64(self.noise_seed);
        for word in [self.epoch, s as u64, k] {
            h = splitmix64(h ^ word);
        }
        ChaCha8Rng::seed_from_u64(h)
    }

    /// Zeroes the F/T sensor on the mean of its next `samples` reads (at least one), as a
    /// software bias does on a real sensor: the bias then carries that mean's noise, and
    /// the reads it takes count as reads of the current state.
    pub fn bias_ft_averaged(&mut self, samples: usize) {
        let n = samples.max(1);
        let mut sum = Vector6::zeros();
        for _ in 0..n {
            sum += self.read_ft().wrench.to_vector6();
        }
        self.ft_bias += sum / n as f64;
    }

    /// Zeroes the F/T sensor at the current load and drift.
    pub fn bias_ft(&mut self) {
        self.ft_bias = self.true_wrench().to_vector6() + self.ft_drift;
    }

    /// Renders one bubble's camera: noisy when `noisy`, else the exact deformed surface. The
    /// noise is keyed on the world's state and the read's index, as [`World::read_ft`]'s.
    pub fn render(&mut self, side: Side, noisy: bool) -> DepthFrame {
        let i = side.index();
        let depth = if noisy {
            let mut rng = self.noise_rng(NoiseStream::camera(side));
            self.renderers[i].render(&self.membranes[i], Some(&mut rng))
        } else {
            self.renderers[i].render::<ChaCha8Rng>(&self.membranes[i], None)
        };
        self.frame(side, depth)
    }

    /// Renders both cameras (left, right), noisy, in parallel; each frame is the one
    /// [`World::render`] of that side would give.
    pub fn render_both(&mut self) -> [DepthFrame; 2] {
        let mut rngs = Side::BOTH.map(|side| self.noise_rng(NoiseStream::camera(side)));
        let [ml, mr] = &self.membranes;
        let [rl, rr] = &self.renderers;
        let [gl, gr] = &mut rngs;
        let (dl, dr) = rayon::join(|| rl.render(ml, Some(gl)), || rr.render(mr, Some(gr)));
        [self.frame(Side::Left, dl), self.frame(Side::Right, dr)]
    }

    fn frame(&mut self, side: Side, depth: Vec<f32>) -> DepthFrame {
        let i = side.index();
        let info = &self.renderers[i].info;
        self.camera_seq[i] += 1;
        DepthFrame {
            frame_id: info.frame_id.clone(),
            seq: self.camera_seq[i],
            stamp_sensor_ns: self.time_ns,
            stamp_host_ns: self.time_ns,
            width: info.width,
            height: info.height,
            depth_m: depth,
            noise_m: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::splitmix64;

    #[test]
    fn noise_keys_are_the_splitmix64_stream() {
        // SplitMix64's published first outputs from state 0 and state 1 (the key stream the
        // hand-written finaliser produced before: the datasets' noise is unchanged).
        assert_eq!(splitmix64(0), 0xe220_a839_7b1d_cdaf);
        assert_eq!(splitmix64(0x9e37_79b9_7f4a_7c15), 0x6e78_9e6a_a1b9_65f4);
    }
}
