//! Corrupt MCAP files are errors, never aborts: the crafted chunk header that makes the `mcap`
//! crate allocate exabytes, other header lies, and seeded random damage.

use membrane_core::Error;
use membrane_core::math::Vector3;
use membrane_core::{Wrench, WrenchSample};
use membrane_sensors::record::{McapReader, Recorder, RecorderOptions, inspect::inspect_reader};
use rand::{Rng, SeedableRng};

fn small_file() -> Vec<u8> {
    let mut rec = Recorder::new(
        "mem",
        std::io::Cursor::new(Vec::new()),
        RecorderOptions::default(),
    )
    .unwrap();
    for seq in 0..20 {
        let s = WrenchSample {
            frame_id: "ft_sensor".into(),
            seq,
            stamp_sensor_ns: seq,
            stamp_host_ns: seq,
            wrench: Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()),
        };
        rec.wrench("/ft", &s).unwrap();
    }
    rec.finish().unwrap().into_inner()
}

/// Offset of the first chunk record (opcode 0x06) found by walking the top-level records.
fn first_chunk_offset(bytes: &[u8]) -> usize {
    let mut pos = 8;
    loop {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if bytes[pos] == 0x06 {
            return pos;
        }
        pos += 9 + len;
    }
}

fn errors_of(name: &str, bytes: Vec<u8>) -> (usize, Vec<Error>) {
    let mut ok = 0;
    let mut errs = Vec::new();
    for item in McapReader::from_bytes(name, bytes) {
        match item {
            Ok(_) => ok += 1,
            Err(e) => errs.push(e),
        }
    }
    (ok, errs)
}

/// The known case: `uncompressed_size` = 3676482329455245891 in a chunk header. The mcap
/// crate aborts with "memory allocation of 3676482329455245891 bytes failed"; we return an error.
#[test]
fn huge_uncompressed_size_is_an_error_not_an_abort() {
    let mut bytes = small_file();
    let chunk = first_chunk_offset(&bytes);
    // Chunk body: start u64, end u64, uncompressed_size u64 at body offset 16.
    let field = chunk + 9 + 16;
    bytes[field..field + 8].copy_from_slice(&3_676_482_329_455_245_891u64.to_le_bytes());
    let (ok, errs) = errors_of("huge.mcap", bytes);
    assert_eq!(ok, 0);
    assert_eq!(errs.len(), 1);
    let msg = errs[0].to_string();
    assert!(msg.contains("huge.mcap"), "{msg}");
    assert!(msg.contains(&format!("offset {chunk}")), "{msg}");
    assert!(msg.contains("3676482329455245891"), "{msg}");
}

#[test]
fn plausible_but_wrong_sizes_and_names_are_errors() {
    let base = small_file();
    let chunk = first_chunk_offset(&base);
    let size_field = chunk + 9 + 16;
    let real = u64::from_le_bytes(base[size_field..size_field + 8].try_into().unwrap());

    // Off by one either way: zstd reports too small a buffer, or the size check fails.
    for claimed in [real - 1, real + 1, real * 1000] {
        let mut b = base.clone();
        b[size_field..size_field + 8].copy_from_slice(&claimed.to_le_bytes());
        let (_, errs) = errors_of("size.mcap", b);
        assert_eq!(errs.len(), 1, "claimed {claimed}");
    }

    // Compression name "zstd" -> "zstx".
    let mut b = base.clone();
    let name_at = chunk + 9 + 28 + 4;
    assert_eq!(&b[name_at..name_at + 4], b"zstd");
    b[name_at + 3] = b'x';
    let (_, errs) = errors_of("name.mcap", b);
    assert!(
        errs[0]
            .to_string()
            .contains("unsupported chunk compression")
    );

    // A wrong CRC.
    let mut b = base.clone();
    b[chunk + 9 + 24] ^= 0xff;
    let (_, errs) = errors_of("crc.mcap", b);
    assert!(errs[0].to_string().contains("crc"), "{}", errs[0]);

    // A record length past the end of the file.
    let mut b = base.clone();
    b[chunk + 1..chunk + 9].copy_from_slice(&(u64::MAX - 3).to_le_bytes());
    let (_, errs) = errors_of("len.mcap", b);
    assert!(errs[0].to_string().contains("truncated"), "{}", errs[0]);

    // Bad magic.
    let mut b = base;
    b[1] = b'X';
    let (_, errs) = errors_of("magic.mcap", b);
    assert!(errs[0].to_string().contains("magic"));
}

/// Seeded random damage: byte flips, overwritten runs and cuts. Nothing may panic or abort,
/// and every run ends after at most one error.
#[test]
fn random_damage_never_aborts() {
    let base = small_file();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..400 {
        let mut b = base.clone();
        for _ in 0..rng.random_range(1..4) {
            if b.is_empty() {
                break;
            }
            let at = rng.random_range(0..b.len());
            match rng.random_range(0..3) {
                0 => b[at] ^= 1 << rng.random_range(0..8),
                1 => {
                    let end = (at + 8).min(b.len());
                    for x in &mut b[at..end] {
                        *x = rng.random();
                    }
                }
                _ => b.truncate(at),
            }
        }
        let (_, errs) = errors_of("random.mcap", b.clone());
        assert!(errs.len() <= 1);
        let inspection = inspect_reader(McapReader::from_bytes("random.mcap", b));
        assert_eq!(inspection.error.is_some(), !errs.is_empty());
    }
}
