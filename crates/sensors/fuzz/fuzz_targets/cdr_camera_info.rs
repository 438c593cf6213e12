//! Fuzzes the CDR decoder of `ros2::CameraInfoMsg`: any input decodes or is an error, never a panic
//! or an allocation sized by a lying length; what decodes re-encodes to a payload that decodes
//! to the same message.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_sensors::record::cdr::Endian;
use membrane_sensors::record::ros2::{CameraInfoMsg, Message};

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = CameraInfoMsg::decode_cdr(data) {
        let again = CameraInfoMsg::decode_cdr(&msg.encode_cdr(Endian::Little))
            .expect("re-encoded message decodes");
        // NaN payloads compare unequal; compare the re-encoded bytes instead.
        assert_eq!(
            again.encode_cdr(Endian::Little),
            msg.encode_cdr(Endian::Little)
        );
    }
});
