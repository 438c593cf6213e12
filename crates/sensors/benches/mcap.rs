//! Recording and reading throughput of PicoFlexx-sized depth frames (224x171 `f32`).
// criterion_group! generates an undocumented pub fn.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use membrane_core::DepthFrame;
use membrane_sensors::record::{McapReader, Recorder, RecorderOptions, decode};
use std::hint::black_box;

const FRAMES: u64 = 50;

fn frames() -> Vec<DepthFrame> {
    (0..FRAMES)
        .map(|i| {
            let depth = (0..224 * 171)
                .map(|p| 0.04 + 1e-6 * ((p as u64 * 7919 + i * 104_729) % 5000) as f32)
                .collect();
            let mut f = DepthFrame::new("bubble_left_optical", 224, 171, depth).unwrap();
            f.seq = i;
            f.stamp_host_ns = i * 33_000_000;
            f
        })
        .collect()
}

fn record(frames: &[DepthFrame]) -> Vec<u8> {
    let mut rec = Recorder::new(
        "bench",
        std::io::Cursor::new(Vec::new()),
        RecorderOptions::default(),
    )
    .unwrap();
    for f in frames {
        rec.depth_frame("/bubble_left/depth", f).unwrap();
    }
    rec.finish().unwrap().into_inner()
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let bytes = record(&frames);
    let mut group = c.benchmark_group("mcap_depth_frames");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(FRAMES * 224 * 171 * 4));
    group.bench_function("record_50_frames", |b| {
        b.iter(|| black_box(record(&frames)))
    });
    group.bench_function("read_decode_50_frames", |b| {
        b.iter(|| {
            let mut n = 0;
            for (i, m) in McapReader::from_bytes("bench", bytes.clone()).enumerate() {
                let f = decode::depth_frame(&m.unwrap(), i as u64).unwrap();
                n += f.depth_m.len();
            }
            black_box(n)
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
