//! Fuzzes the RDT decoders (record, datagram, request, TCP calibration) and the sequence
//! tracker: no input may panic, and whatever decodes must encode back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use membrane_sensors::netft::codec::{self, RECORD_LEN};
use membrane_sensors::netft::{
    Calibration, CalibrationInfo, RdtRecord, RdtRequest, SequenceTracker, SequenceVerdict,
};

fuzz_target!(|data: &[u8]| {
    match RdtRecord::decode(data) {
        Ok(r) => {
            assert_eq!(data.len(), RECORD_LEN);
            assert_eq!(&r.encode()[..], data);
            let w = r.wrench(&Calibration::default());
            assert!(
                w.force_n
                    .iter()
                    .chain(w.torque_nm.iter())
                    .all(|v| v.is_finite())
            );
        }
        Err(_) => assert_ne!(data.len(), RECORD_LEN),
    }

    if let Ok(records) = codec::decode_datagram(data) {
        let n = records.len();
        assert!(n >= 1 && n * RECORD_LEN == data.len());
        let mut tracker = SequenceTracker::new();
        for (i, r) in records.enumerate() {
            assert_eq!(&r.encode()[..], &data[i * RECORD_LEN..(i + 1) * RECORD_LEN]);
            tracker.observe(r.rdt_sequence);
        }
        let c = tracker.counts();
        assert!(c.out_of_order + c.duplicates < n as u64);
    }

    if let Ok(request) = RdtRequest::decode(data) {
        assert_eq!(&request.encode()[..], data);
    }

    if let Ok(info) = CalibrationInfo::decode(data) {
        assert_eq!(&info.encode()[..], data);
        if let Ok(cal) = info.to_calibration() {
            assert!(cal.counts_per_force > 0.0 && cal.counts_per_torque > 0.0);
        }
    }

    // Any stream of sequence numbers: one verdict per number, counters consistent.
    let mut tracker = SequenceTracker::new();
    let (mut fresh, mut n, mut gaps) = (0u64, 0u64, 0u64);
    let mut last_extended = None;
    for word in data.chunks_exact(4) {
        n += 1;
        let seq = u32::from_be_bytes([word[0], word[1], word[2], word[3]]);
        if let SequenceVerdict::Fresh { extended, gap } = tracker.observe(seq) {
            fresh += 1;
            gaps += u64::from(gap);
            if let Some(prev) = last_extended {
                assert!(extended > prev);
            }
            last_extended = Some(extended);
        }
    }
    let c = tracker.counts();
    assert_eq!(fresh + c.out_of_order + c.duplicates, n);
    assert!(c.lost <= gaps);
});
