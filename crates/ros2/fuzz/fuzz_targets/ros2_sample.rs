//! Fuzzes what a subscription reads before the payload: the rmw_zenoh attachment (sequence
//! number, timestamp, GID), the key expression of a sample and a liveliness token. Any input
//! is a value or an error (`None`), never a panic; an attachment re-encodes to itself.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_ros2::attachment::Attachment;
use membrane_ros2::keyexpr::parse_topic_key;
use membrane_ros2::liveliness::Entity;

fuzz_target!(|data: &[u8]| {
    if let Ok(a) = Attachment::decode(data) {
        assert_eq!(Attachment::decode(&a.encode()).expect("re-encoded"), a);
    }
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = parse_topic_key(text);
    if let Ok(e) = Entity::parse(text) {
        let _ = e.keyexpr();
        let _ = e.gid();
    }
});
