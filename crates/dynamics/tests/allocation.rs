//! Once warm, a batched query allocates nothing.
// A global allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use candle_core::Device;
use membrane_dynamics::data::synthetic_linear;
use membrane_dynamics::pointnet::PretrainConfig;
use membrane_dynamics::shapes::procedural_set;
use membrane_dynamics::train::{TrainInput, encode_latents, train_model};
use membrane_dynamics::{
    DynamicsModel, FixedModel, JacobianModel, LearnedKind, LinearCodec, PointNet, PointNetConfig,
    StateKind, TrainConfig,
};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn warm_queries_do_not_allocate() {
    let codec = LinearCodec::random(1, 0.002, 0.0);
    let data = synthetic_linear(&codec, 6, 6, 2);
    let latents = encode_latents(&codec, &data, &Device::Cpu).unwrap();
    let (train, val) = data.split(0.2, 0);
    let set = procedural_set(2, 16, 1).unwrap();
    let pcfg = PretrainConfig {
        network: PointNetConfig {
            point_widths: vec![8],
            feature_dim: 8,
            points: 16,
            scale_per_m: 10.0,
        },
        epochs: 1,
        ..PretrainConfig::default()
    };
    let pointnet = PointNet::pretrain(&set, &pcfg, &Device::Cpu, |_, _| {})
        .unwrap()
        .0;
    let cfg = TrainConfig {
        epochs: 1,
        ..TrainConfig::default()
    };
    let mut models: Vec<Box<dyn DynamicsModel>> = vec![
        Box::new(FixedModel::new(StateKind::Latent)),
        Box::new(JacobianModel::default()),
    ];
    for kind in LearnedKind::ALL {
        let input = TrainInput {
            data: &data,
            train: &train,
            val: &val,
            codec: Some(&codec),
            latents: Some(&latents),
            pointnet: &pointnet,
        };
        models.push(Box::new(
            train_model(kind, input, &cfg, &Device::Cpu, &mut |_| {})
                .unwrap()
                .0,
        ));
    }
    let k = 200;
    for m in &mut models {
        m.set_tool(&data.tools[0]).unwrap();
        let sd = m.state_kind().state_dim();
        let state = vec![0.01f32; k * sd];
        let action = vec![0.01f32; k * 4];
        let mut next = vec![0.0f32; k * sd];
        m.predict(&state, &action, &mut next).unwrap();
        let before = ALLOCS.load(Ordering::Relaxed);
        for _ in 0..3 {
            m.predict(&state, &action, &mut next).unwrap();
            m.predict(&state[..sd * 10], &action[..40], &mut next[..sd * 10])
                .unwrap();
        }
        assert_eq!(
            ALLOCS.load(Ordering::Relaxed),
            before,
            "{} allocated",
            m.name()
        );
    }
}
