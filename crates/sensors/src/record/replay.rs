//! Replay backends: a recording played back as a [`DepthCamera`], a [`WrenchSensor`] or a
//! [`Robot`].
//!
//! Both read our channels and ROS 2 ones (see [`super::decode`]), stream the file (nothing is
//! loaded beyond the current chunk), return frames as fast as they are asked for, and end with
//! [`Error::EndOfStream`]. A message that does not decode is returned as its error and the
//! stream goes on with the next; a corrupt or truncated file returns its error once, then
//! `EndOfStream`.

use super::decode::{self, ChannelKind};
use super::read::McapReader;
use super::topics;
use crate::error::{Error, Result};
use membrane_core::action::BoundedAction;
use membrane_core::camera::DepthCamera;
use membrane_core::frame::{CameraInfo, DepthFrame};
use membrane_core::math::Pose3;
use membrane_core::robot::{Robot, RobotLimits};
use membrane_core::wrench::{Wrench, WrenchSample};
use membrane_core::wrench_sensor::WrenchSensor;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// Streams the messages of one topic of a recording, counting its messages.
struct TopicStream {
    reader: McapReader<BufReader<File>>,
    topic: String,
    /// Index of the next message of the topic.
    index: u64,
    ended: bool,
    source_name: String,
}

impl TopicStream {
    fn open(path: &Path, topic: &str) -> Result<Self> {
        Ok(Self {
            reader: McapReader::open(path)?,
            topic: topic.to_owned(),
            index: 0,
            ended: false,
            source_name: format!("{} {topic}", path.display()),
        })
    }

    /// The next message of the topic with its index.
    fn next(&mut self) -> Result<(super::read::RecordedMessage, u64)> {
        if self.ended {
            return Err(Error::EndOfStream {
                source_name: self.source_name.clone(),
            });
        }
        for item in self.reader.by_ref() {
            let msg = match item {
                Ok(msg) => msg,
                Err(e) => {
                    self.ended = true;
                    return Err(e);
                }
            };
            if msg.channel.topic == self.topic {
                let index = self.index;
                self.index += 1;
                return Ok((msg, index));
            }
        }
        self.ended = true;
        Err(Error::EndOfStream {
            source_name: self.source_name.clone(),
        })
    }
}

/// A recorded depth channel played back as a camera.
///
/// ```
/// use membrane_sensors::record::{Recorder, RecorderOptions, ReplayCamera};
/// use membrane_core::{CameraInfo, DepthCamera, DepthFrame, Error};
///
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("log.mcap");
/// let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
/// rec.camera_info("/cam/info", 0, &CameraInfo::pinhole("cam", 2, 1, 100.0)).unwrap();
/// rec.depth_frame("/cam/depth", &DepthFrame::new("cam", 2, 1, vec![0.04, 0.05]).unwrap())
///     .unwrap();
/// rec.finish().unwrap();
///
/// let mut cam = ReplayCamera::open(&path, "/cam/depth").unwrap();
/// assert_eq!(cam.capture().unwrap().depth_m, vec![0.04, 0.05]);
/// assert!(matches!(cam.capture(), Err(Error::EndOfStream { .. })));
/// ```
pub struct ReplayCamera {
    stream: TopicStream,
    info: CameraInfo,
}

impl ReplayCamera {
    /// Opens a depth topic; its camera model is the first camera-info message in the file whose
    /// frame id matches the topic's first frame.
    pub fn open(path: impl AsRef<Path>, depth_topic: &str) -> Result<Self> {
        let path = path.as_ref();
        let info = find_camera_info(path, depth_topic)?;
        Self::with_camera_info(path, depth_topic, info)
    }

    /// Opens a depth topic with a given camera model.
    pub fn with_camera_info(
        path: impl AsRef<Path>,
        depth_topic: &str,
        info: CameraInfo,
    ) -> Result<Self> {
        Ok(Self {
            stream: TopicStream::open(path.as_ref(), depth_topic)?,
            info,
        })
    }
}

/// Scans a file for the first frame of `depth_topic` and a camera model of the same frame id.
fn find_camera_info(path: &Path, depth_topic: &str) -> Result<CameraInfo> {
    let mut first_frame: Option<DepthFrame> = None;
    let mut infos: Vec<CameraInfo> = Vec::new();
    let mut depth_index = 0u64;
    let mut info_index = std::collections::HashMap::<String, u64>::new();
    for item in McapReader::open(path)? {
        let msg = item?;
        match ChannelKind::of(&msg.channel) {
            ChannelKind::Depth if msg.channel.topic == depth_topic && first_frame.is_none() => {
                first_frame = Some(decode::depth_frame(&msg, depth_index)?);
                depth_index += 1;
            }
            ChannelKind::CameraInfo => {
                let index = info_index.entry(msg.channel.topic.clone()).or_default();
                infos.push(decode::camera_info(&msg, *index)?);
                *index += 1;
            }
            _ => {}
        }
        if let Some(frame) = &first_frame
            && let Some(info) = infos.iter().find(|i| i.frame_id == frame.frame_id)
        {
            if (info.width, info.height) != (frame.width, frame.height) {
                return Err(Error::ShapeMismatch {
                    what: format!("camera info of {} in {}", frame.frame_id, path.display()),
                    expected_width: info.width,
                    expected_height: info.height,
                    got_width: frame.width,
                    got_height: frame.height,
                });
            }
            return Ok(info.clone());
        }
    }
    Err(match first_frame {
        None => Error::InvalidParameter {
            field: format!("depth topic {depth_topic}"),
            reason: format!("no depth frames on it in {}", path.display()),
        },
        Some(frame) => Error::InvalidParameter {
            field: format!("depth topic {depth_topic}"),
            reason: format!(
                "no camera info for frame {} in {}",
                frame.frame_id,
                path.display()
            ),
        },
    })
}

impl DepthCamera for ReplayCamera {
    fn camera_info(&self) -> &CameraInfo {
        &self.info
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let (msg, index) = self.stream.next()?;
        let frame = decode::depth_frame(&msg, index)?;
        if (frame.width, frame.height) != (self.info.width, self.info.height) {
            return Err(Error::Decode {
                channel: msg.channel.topic.clone(),
                index,
                reason: format!(
                    "frame is {}x{}, the camera model {}x{}",
                    frame.width, frame.height, self.info.width, self.info.height
                ),
            });
        }
        Ok(frame)
    }
}

/// A recorded wrench channel played back as a force/torque sensor.
pub struct ReplayWrench {
    path: PathBuf,
    stream: TopicStream,
    frame_id: String,
    /// The raw wrench of the last sample returned, for [`WrenchSensor::bias`].
    last_raw: Option<Wrench>,
    /// A sample read by `bias` before any `read`, returned by the next `read`.
    peeked: Option<WrenchSample>,
    bias: Wrench,
}

impl ReplayWrench {
    /// Opens a wrench topic; its frame id is that of its first sample.
    pub fn open(path: impl AsRef<Path>, topic: &str) -> Result<Self> {
        let path = path.as_ref();
        let mut probe = TopicStream::open(path, topic)?;
        let frame_id = match probe.next() {
            Ok((msg, index)) => decode::wrench_sample(&msg, index)?.frame_id,
            Err(Error::EndOfStream { .. }) => {
                return Err(Error::InvalidParameter {
                    field: format!("wrench topic {topic}"),
                    reason: format!("no samples on it in {}", path.display()),
                });
            }
            Err(e) => return Err(e),
        };
        Ok(Self {
            path: path.to_owned(),
            stream: TopicStream::open(path, topic)?,
            frame_id,
            last_raw: None,
            peeked: None,
            bias: Wrench::default(),
        })
    }

    /// The recording being replayed.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn next_raw(&mut self) -> Result<WrenchSample> {
        if let Some(sample) = self.peeked.take() {
            return Ok(sample);
        }
        let (msg, index) = self.stream.next()?;
        decode::wrench_sample(&msg, index)
    }
}

impl WrenchSensor for ReplayWrench {
    fn frame_id(&self) -> &str {
        &self.frame_id
    }

    fn read(&mut self) -> Result<WrenchSample> {
        let mut sample = self.next_raw()?;
        self.last_raw = Some(sample.wrench);
        sample.wrench = sample.wrench - self.bias;
        Ok(sample)
    }

    /// Zeroes at the last sample returned, or at the next one (which `read` then still
    /// returns) before any read.
    fn bias(&mut self) -> Result<()> {
        let raw = match self.last_raw {
            Some(w) => w,
            None => {
                let sample = self.next_raw()?;
                let w = sample.wrench;
                self.peeked = Some(sample);
                w
            }
        };
        self.bias = raw;
        Ok(())
    }
}

/// A recorded robot played back: the measured grasp pose and gripper width follow the log, one
/// recorded sample per motion command.
///
/// A robot sample is a `world -> grasp` transform on [`topics::TF`] and a width on
/// [`topics::GRIPPER_STATE`]; a recording holds one at the start and one after every motion
/// command ([`Robot::execute`], [`Robot::move_to`], [`Robot::set_width`]), as a robot that
/// records what it measured after each settled command would write them. The replay does not
/// move in answer to commands: each motion command advances it to the next recorded sample,
/// whatever was asked, and [`ReplayRobot::commands`] counts them; [`Robot::hold`] does not
/// advance. Queries ([`Robot::grasp_pose`], [`Robot::gripper_width_m`]) return the current
/// sample as often as they are asked. A command past the last sample is
/// [`Error::EndOfStream`]; a recording without a width channel fails only
/// [`Robot::gripper_width_m`], naming the topic.
pub struct ReplayRobot {
    poses: TopicStream,
    widths: Option<TopicStream>,
    limits: RobotLimits,
    x_world_grasp: Pose3,
    width_m: Option<f64>,
    commands: u64,
    source_name: String,
}

impl ReplayRobot {
    /// Opens the robot of a recording (`world -> grasp` on [`topics::TF`], widths on
    /// [`topics::GRIPPER_STATE`]) with the limits it reports; the first sample is current.
    ///
    /// Errors: no `world -> grasp` transform in the file, or a malformed first sample.
    pub fn open(path: impl AsRef<Path>, limits: RobotLimits) -> Result<Self> {
        let path = path.as_ref();
        let mut robot = Self {
            poses: TopicStream::open(path, topics::TF)?,
            widths: Some(TopicStream::open(path, topics::GRIPPER_STATE)?),
            limits,
            x_world_grasp: Pose3::identity(),
            width_m: None,
            commands: 0,
            source_name: format!("{} robot", path.display()),
        };
        robot.advance().map_err(|e| match e {
            Error::EndOfStream { .. } => Error::InvalidParameter {
                field: format!("{} world -> grasp", topics::TF),
                reason: format!("no robot pose in {}", path.display()),
            },
            e => e,
        })?;
        Ok(robot)
    }

    /// Motion commands received so far.
    pub fn commands(&self) -> u64 {
        self.commands
    }

    /// Moves to the next recorded sample.
    fn advance(&mut self) -> Result<()> {
        loop {
            let (msg, index) = self.poses.next().map_err(|e| match e {
                Error::EndOfStream { .. } => Error::EndOfStream {
                    source_name: self.source_name.clone(),
                },
                e => e,
            })?;
            if decode::ChannelKind::of(&msg.channel) != decode::ChannelKind::Transform {
                continue;
            }
            let t = decode::transform(&msg, index)?;
            if t.parent_frame_id == "world" && t.child_frame_id == "grasp" {
                self.x_world_grasp = t.pose;
                break;
            }
        }
        if let Some(widths) = &mut self.widths {
            match widths.next() {
                Ok((msg, index)) => self.width_m = Some(decode::gripper_state(&msg, index)?),
                // No width at all in the file: the robot has poses only.
                Err(Error::EndOfStream { .. }) if self.width_m.is_none() => self.widths = None,
                Err(Error::EndOfStream { .. }) => {
                    return Err(Error::EndOfStream {
                        source_name: self.source_name.clone(),
                    });
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    fn command(&mut self) -> Result<()> {
        self.commands += 1;
        self.advance()
    }
}

impl Robot for ReplayRobot {
    fn grasp_pose(&mut self) -> Result<Pose3> {
        Ok(self.x_world_grasp)
    }

    fn gripper_width_m(&mut self) -> Result<f64> {
        self.width_m.ok_or_else(|| Error::InvalidParameter {
            field: topics::GRIPPER_STATE.to_owned(),
            reason: format!("{} has no gripper widths", self.source_name),
        })
    }

    fn limits(&self) -> RobotLimits {
        self.limits
    }

    /// Advances the recording; a recording does not say whether its robot met its force
    /// limit, so the report is the default one.
    fn execute(&mut self, _action: BoundedAction) -> Result<membrane_core::StepReport> {
        self.command()?;
        Ok(membrane_core::StepReport::default())
    }

    fn move_to(&mut self, _x_world_grasp: Pose3) -> Result<()> {
        self.command()
    }

    fn set_width(&mut self, _width_m: f64) -> Result<()> {
        self.command()
    }

    fn hold(&mut self) -> Result<()> {
        Ok(())
    }
}
