//! Fuzzes the MCAP reading path: record walk, chunk validation and decompression, and typed
//! decoding of every message (our JSON channels and ROS 2 CDR), plus the inspection summary.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_sensors::record::inspect::inspect_reader;
use membrane_sensors::record::{ChannelKind, McapReader, decode};

fuzz_target!(|data: &[u8]| {
    let mut errors = 0;
    for (index, item) in McapReader::from_bytes("fuzz.mcap", data.to_vec()).enumerate() {
        let msg = match item {
            Ok(msg) => msg,
            Err(_) => {
                errors += 1;
                continue;
            }
        };
        let index = index as u64;
        let _ = match ChannelKind::of(&msg.channel) {
            ChannelKind::Depth => decode::depth_frame(&msg, index).map(|_| ()),
            ChannelKind::Wrench => decode::wrench_sample(&msg, index).map(|_| ()),
            ChannelKind::CameraInfo => decode::camera_info(&msg, index).map(|_| ()),
            ChannelKind::Transform => decode::transform(&msg, index).map(|_| ()),
            ChannelKind::Other => Ok(()),
        };
    }
    // The iterator ends after its first error.
    assert!(errors <= 1);
    let inspection = inspect_reader(McapReader::from_bytes("fuzz.mcap", data.to_vec()));
    assert_eq!(inspection.error.is_some(), errors == 1);
});
