//! The library half of the `membrane` binary: what the binary and its tests share.
//!
//! The binary's commands are `run` (one closed-loop episode on the simulated backend or over
//! ROS 2, [`ros2_rig`]), `inspect` (summaries of MCAP recordings, ours and ROS 2 bags),
//! `netft-emulator` (the ATI Net F/T RDT protocol served on UDP), `record-sim` (a recording of
//! the simulated sensors, the sample MCAP file), `ros2 topics|record|sim-bridge` (the live ROS 2
//! backend over Zenoh) and `version`. Output, errors
//! and broken pipes go through `membrane-output`, like every binary and example of the workspace.
#![warn(missing_docs)]

pub mod connect;
pub mod ros2_rig;
pub mod ros2_sim;

/// The result type of the library half (`anyhow`: this is the application's wiring).
pub type Result<T> = anyhow::Result<T>;

/// The workspace crates this build of `membrane` links, in layering order (the `[dependencies]`
/// of this package that are workspace crates; a test keeps the list in step with the manifest).
pub const CRATES: &[&str] = &[
    "membrane-output",
    "membrane-core",
    "membrane-sensors",
    "membrane-scene",
    "membrane-sim",
    "membrane-tasks",
    "membrane-control",
    "membrane-ros2",
];

/// What `membrane version` prints: the version, then the workspace crates of the build (all at
/// the same workspace version).
pub fn version_text() -> String {
    format!(
        "membrane {}\ncrates (all {}): {}\n",
        env!("CARGO_PKG_VERSION"),
        env!("CARGO_PKG_VERSION"),
        CRATES.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crate_list_is_the_manifests() {
        let manifest: toml::Table = include_str!("../Cargo.toml").parse().unwrap();
        let mut deps: Vec<&str> = manifest["dependencies"]
            .as_table()
            .unwrap()
            .keys()
            .map(String::as_str)
            .filter(|k| k.starts_with("membrane-"))
            .collect();
        deps.sort_unstable();
        let mut listed = CRATES.to_vec();
        listed.sort_unstable();
        assert_eq!(deps, listed);
        assert!(version_text().starts_with(&format!("membrane {}\n", env!("CARGO_PKG_VERSION"))));
    }
}
