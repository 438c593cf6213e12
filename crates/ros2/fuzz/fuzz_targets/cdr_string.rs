//! Fuzzes the CDR decoder of `std_msgs/msg/String` (the simulator's side channel): any input
//! decodes or is an error, never a panic; what decodes re-encodes to a payload that decodes to
//! the same message.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_ros2::sim::StringMsg;
use membrane_sensors::record::cdr::Endian;
use membrane_sensors::record::ros2::Message;

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = StringMsg::decode_cdr(data) {
        for endian in [Endian::Little, Endian::Big] {
            let again =
                StringMsg::decode_cdr(&msg.encode_cdr(endian)).expect("re-encoded message decodes");
            assert_eq!(again, msg);
        }
    }
});
