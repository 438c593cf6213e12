//! ROS 2 type hashes (`RIHS01_<sha256 hex>`), computed from the message layouts in
//! [`membrane_sensors::record::ros2::SCHEMAS`].
//!
//! The rules are REP-2011's type description hashing as `rosidl_generator_type_description`
//! implements them: a `TypeDescription` of the type (its name and, per field, the name and a
//! `FieldType` of `type_id`, `capacity`, `string_capacity`, `nested_type_name`; default values
//! left out) plus the descriptions of every type it references, sorted by name, serialised as
//! JSON with `", "` and `": "` separators and keys in declaration order, then hashed with
//! SHA-256. rmw_zenoh puts the result in every key expression and liveliness token, so a type
//! whose layout differs from the peer's never matches.

use crate::error::{Error, Result};
use membrane_sensors::record::ros2::{self, Field, MessageSchema};
use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// Prefix of version 1 of the ROS interface hashing standard.
pub const RIHS01_PREFIX: &str = "RIHS01_";

/// Type name of `std_msgs/msg/String`.
pub const STRING: &str = "std_msgs/msg/String";

/// The layout of `std_msgs/msg/String` (for its type hash).
pub const STRING_SCHEMA: MessageSchema = MessageSchema {
    name: STRING,
    fields: &[Field {
        name: "data",
        ty: "string",
    }],
};

/// Layouts this crate adds to the shared ones: `std_msgs/msg/String` of the simulator's side
/// channel ([`crate::sim`]), whose fields are all primitive.
pub const OWN_SCHEMAS: [MessageSchema; 1] = [STRING_SCHEMA];

fn schema(name: &str) -> Option<&'static MessageSchema> {
    static OWN: [MessageSchema; 1] = OWN_SCHEMAS;
    ros2::schema(name).or_else(|| OWN.iter().find(|s| s.name == name))
}

/// `type_description_interfaces/msg/FieldType` of one field: `(type_id, capacity,
/// string_capacity, nested_type_name)`.
fn field_type(ty: &str, owner: &str) -> Result<(u32, u64, u64, String)> {
    let bad = |reason: String| Error::TypeDescription {
        type_name: owner.to_owned(),
        reason,
    };
    // Array suffix: `[]` unbounded sequence, `[N]` array, `[<=N]` bounded sequence.
    let (base, offset, capacity) = match ty.find('[') {
        None => (ty, 0, 0),
        Some(i) => {
            let inner = ty[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| bad(format!("field type {ty:?} has an unclosed bracket")))?;
            let parse = |n: &str| {
                n.parse::<u64>()
                    .map_err(|_| bad(format!("field type {ty:?} has a bad size")))
            };
            match inner {
                "" => (&ty[..i], 144, 0),
                n if n.starts_with("<=") => (&ty[..i], 96, parse(&n[2..])?),
                n => (&ty[..i], 48, parse(n)?),
            }
        }
    };
    let (id, string_capacity, nested) = match base {
        "int8" => (2, 0, String::new()),
        // `.msg` maps `char` to `uint8` and `byte` to `octet`.
        "uint8" | "char" => (3, 0, String::new()),
        "int16" => (4, 0, String::new()),
        "uint16" => (5, 0, String::new()),
        "int32" => (6, 0, String::new()),
        "uint32" => (7, 0, String::new()),
        "int64" => (8, 0, String::new()),
        "uint64" => (9, 0, String::new()),
        "float32" => (10, 0, String::new()),
        "float64" => (11, 0, String::new()),
        "bool" => (15, 0, String::new()),
        "byte" => (16, 0, String::new()),
        "string" => (17, 0, String::new()),
        "wstring" => (18, 0, String::new()),
        s if s.starts_with("string<=") => (21, parse_bound(s, ty, owner)?, String::new()),
        s if s.starts_with("wstring<=") => (22, parse_bound(s, ty, owner)?, String::new()),
        s if s.contains('/') => (1, 0, s.to_owned()),
        s => return Err(bad(format!("unknown field type {s:?}"))),
    };
    Ok((id + offset, capacity, string_capacity, nested))
}

fn parse_bound(s: &str, ty: &str, owner: &str) -> Result<u64> {
    s.split_once("<=")
        .and_then(|(_, n)| n.parse().ok())
        .ok_or_else(|| Error::TypeDescription {
            type_name: owner.to_owned(),
            reason: format!("field type {ty:?} has a bad string bound"),
        })
}

fn write_json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            c if c.is_ascii() && !c.is_ascii_control() => out.push(c),
            c => {
                // json.dumps(ensure_ascii=True): \uXXXX, surrogate pairs beyond the BMP.
                let mut buf = [0u16; 2];
                for unit in c.encode_utf16(&mut buf) {
                    let _ = write!(out, "\\u{unit:04x}");
                }
            }
        }
    }
    out.push('"');
}

fn write_individual(out: &mut String, schema: &MessageSchema) -> Result<()> {
    out.push_str("{\"type_name\": ");
    write_json_string(out, schema.name);
    out.push_str(", \"fields\": [");
    for (i, field) in schema.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let (id, capacity, string_capacity, nested) = field_type(field.ty, schema.name)?;
        out.push_str("{\"name\": ");
        write_json_string(out, field.name);
        let _ = write!(
            out,
            ", \"type\": {{\"type_id\": {id}, \"capacity\": {capacity}, \"string_capacity\": {string_capacity}, \"nested_type_name\": "
        );
        write_json_string(out, &nested);
        out.push_str("}}");
    }
    out.push_str("]}");
    Ok(())
}

/// The JSON text that is hashed for `type_name` (see the module documentation).
pub fn hashable_description(type_name: &str) -> Result<String> {
    let unknown = |what: &str| Error::TypeDescription {
        type_name: type_name.to_owned(),
        reason: format!("{what} is not a known message layout"),
    };
    let top = schema(type_name).ok_or_else(|| unknown(type_name))?;
    let mut deps = match ros2::schema(type_name) {
        Some(_) => ros2::dependencies(type_name).ok_or_else(|| unknown("a referenced type"))?,
        // Our own layouts ([`OWN_SCHEMAS`]) have primitive fields only.
        None => Vec::new(),
    };
    deps.sort_unstable();
    let mut out = String::from("{\"type_description\": ");
    write_individual(&mut out, top)?;
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, dep) in deps.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let schema = schema(dep).ok_or_else(|| unknown(dep))?;
        write_individual(&mut out, schema)?;
    }
    out.push_str("]}");
    Ok(out)
}

/// The RIHS01 type hash of a message type, `RIHS01_` and 64 lowercase hex digits.
///
/// ```
/// let hash = membrane_ros2::type_hash::type_hash("geometry_msgs/msg/WrenchStamped").unwrap();
/// assert_eq!(
///     hash,
///     "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"
/// );
/// ```
pub fn type_hash(type_name: &str) -> Result<String> {
    let digest = Sha256::digest(hashable_description(type_name)?.as_bytes());
    let mut out = String::with_capacity(RIHS01_PREFIX.len() + 64);
    out.push_str(RIHS01_PREFIX);
    for b in digest {
        let _ = write!(out, "{b:02x}");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hashes published by ROS 2 (Jazzy and later) for the types the backend uses, as
    /// `ros2 topic info -v` prints them and as rmw_zenoh puts them in key expressions.
    const KNOWN: [(&str, &str); 10] = [
        (
            // rmw_zenoh's design document's example key, `0/chatter/std_msgs::msg::dds_::String_/...`.
            "std_msgs/msg/String",
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        ),
        (
            "sensor_msgs/msg/Image",
            "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
        ),
        (
            "sensor_msgs/msg/CameraInfo",
            "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
        ),
        (
            "geometry_msgs/msg/WrenchStamped",
            "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
        ),
        (
            "geometry_msgs/msg/PoseStamped",
            "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
        ),
        (
            "tf2_msgs/msg/TFMessage",
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
        ),
        (
            "sensor_msgs/msg/JointState",
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        ),
        (
            "trajectory_msgs/msg/JointTrajectory",
            "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
        ),
        (
            "std_msgs/msg/Header",
            "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
        ),
        (
            "builtin_interfaces/msg/Time",
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        ),
    ];

    #[test]
    fn hashes_match_the_published_ones() {
        for (name, hash) in KNOWN {
            assert_eq!(type_hash(name).unwrap(), hash, "{name}");
        }
        // Every top-level message type the backend uses has a known hash to compare with.
        for name in ros2::MESSAGE_TYPES {
            assert!(KNOWN.iter().any(|(n, _)| *n == name), "{name}");
        }
    }

    #[test]
    fn description_json_has_the_reference_layout() {
        assert_eq!(
            hashable_description("builtin_interfaces/msg/Time").unwrap(),
            "{\"type_description\": {\"type_name\": \"builtin_interfaces/msg/Time\", \"fields\": [{\"name\": \"sec\", \"type\": {\"type_id\": 6, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}, {\"name\": \"nanosec\", \"type\": {\"type_id\": 7, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}, \"referenced_type_descriptions\": []}"
        );
    }

    #[test]
    fn field_types_follow_field_type_msg() {
        assert_eq!(
            field_type("float64[9]", "t").unwrap(),
            (59, 9, 0, String::new())
        );
        assert_eq!(
            field_type("uint8[]", "t").unwrap(),
            (147, 0, 0, String::new())
        );
        assert_eq!(
            field_type("int32[<=5]", "t").unwrap(),
            (102, 5, 0, String::new())
        );
        assert_eq!(
            field_type("string<=8[]", "t").unwrap(),
            (165, 0, 8, String::new())
        );
        assert_eq!(
            field_type("geometry_msgs/msg/TransformStamped[]", "t").unwrap(),
            (145, 0, 0, "geometry_msgs/msg/TransformStamped".to_owned())
        );
        assert!(field_type("float128", "t").is_err());
        assert!(field_type("float64[x]", "t").is_err());
        assert!(type_hash("foo_msgs/msg/Bar").is_err());
    }

    #[test]
    fn json_strings_are_escaped_like_python() {
        let mut s = String::new();
        write_json_string(&mut s, "a\"b\\c\u{e9}\u{1f600}\n");
        assert_eq!(s, "\"a\\\"b\\\\c\\u00e9\\ud83d\\ude00\\n\"");
    }
}
