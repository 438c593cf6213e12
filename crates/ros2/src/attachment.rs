//! The attachment rmw_zenoh puts on every published sample: the publisher's sequence number,
//! the source timestamp and the publisher's GID.
//!
//! rmw_zenoh serialises it with zenoh-ext's serializer (its `AttachmentData`): an `int64`
//! sequence number (little endian, from 1 per publisher), an `int64` source timestamp in
//! nanoseconds since the Unix epoch, then the 16-byte GID as a sequence (a LEB128 length, 16,
//! then the bytes): 33 bytes in all. Subscribers use the sequence number to detect lost
//! samples and the GID to tell publishers apart.

use crate::error::{Error, Result};

/// Size of the GID (`RMW_GID_STORAGE_SIZE`).
pub const GID_LEN: usize = 16;
/// Size of an encoded attachment.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// One sample's attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per-publisher sequence number, from 1.
    pub sequence_number: i64,
    /// When the publisher sent the sample, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub source_gid: [u8; GID_LEN],
}

impl Attachment {
    /// The 33-byte encoding.
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = GID_LEN as u8;
        out[17..].copy_from_slice(&self.source_gid);
        out
    }

    /// Decodes an attachment; anything but the 33-byte layout is an error.
    pub fn decode(bytes: &[u8]) -> Result<Self> {
        let bad = |reason: String| Error::Attachment { reason };
        if bytes.len() != ATTACHMENT_LEN {
            return Err(bad(format!(
                "{} bytes, expected {ATTACHMENT_LEN}",
                bytes.len()
            )));
        }
        if bytes[16] as usize != GID_LEN {
            return Err(bad(format!("gid length {}, expected {GID_LEN}", bytes[16])));
        }
        let i64_at = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[i..i + 8]);
            i64::from_le_bytes(b)
        };
        let mut source_gid = [0u8; GID_LEN];
        source_gid.copy_from_slice(&bytes[17..]);
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp_ns: i64_at(8),
            source_gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_byte_exact_and_round_trips() {
        let gid: [u8; 16] = std::array::from_fn(|i| i as u8 + 0xa0);
        let a = Attachment {
            sequence_number: 0x0102,
            source_timestamp_ns: -2,
            source_gid: gid,
        };
        let bytes = a.encode();
        let mut expected = vec![0x02, 0x01, 0, 0, 0, 0, 0, 0];
        expected.extend_from_slice(&[0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff]);
        expected.push(16);
        expected.extend_from_slice(&gid);
        assert_eq!(bytes.to_vec(), expected);
        assert_eq!(Attachment::decode(&bytes).unwrap(), a);
    }

    #[test]
    fn other_layouts_are_errors() {
        let bytes = Attachment {
            sequence_number: 1,
            source_timestamp_ns: 1,
            source_gid: [0; 16],
        }
        .encode();
        assert!(Attachment::decode(&bytes[..32]).is_err());
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert!(Attachment::decode(&longer).is_err());
        let mut bad_len = bytes;
        bad_len[16] = 12;
        assert!(Attachment::decode(&bad_len).is_err());
        assert!(Attachment::decode(&[]).is_err());
    }
}
