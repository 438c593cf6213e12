//! Fuzzes the parsers of the simulator's side channel: a ground-truth message (with its
//! run-length encoded ink, whose size and runs come from the wire) and a feeder request. Any
//! text parses or is an error, never a panic or an allocation sized by a lying mask size.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_ros2::sim::{FeederRequest, GroundTruthMsg};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = GroundTruthMsg::from_json(text)
        && let Some(ink) = &m.world.ink
    {
        let mask = ink.to_mask().expect("a parsed message's ink is valid");
        assert_eq!(mask.iter().filter(|p| **p).count() as u64, ink.count());
    }
    let _ = FeederRequest::from_json(text);
});
