//! [`Side`]: which finger (and so which bubble, camera and deformation map).

use serde::{Deserialize, Serialize};

/// Which finger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The finger on the grasp frame's -x side.
    Left,
    /// The finger on the grasp frame's +x side.
    Right,
}

impl Side {
    /// Both sides, left first (the order of `MembraneState::deformation`).
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// Index 0 for left, 1 for right.
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    /// `left` or `right` (the word used in topic names and files).
    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }

    /// The name of this side's camera optical frame.
    pub fn camera_frame_id(self) -> &'static str {
        match self {
            Side::Left => "pico_flexx_left_optical_frame",
            Side::Right => "pico_flexx_right_optical_frame",
        }
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_names() {
        assert_eq!(Side::BOTH.map(Side::index), [0, 1]);
        assert_eq!(Side::Right.to_string(), "right");
        assert_eq!(
            Side::Left.camera_frame_id(),
            "pico_flexx_left_optical_frame"
        );
    }
}
