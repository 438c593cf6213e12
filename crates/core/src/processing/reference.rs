//! The undeformed reference of a membrane, and deformation maps against it.

use super::{check_frame, is_valid_depth};
use crate::error::{Error, Result};
use crate::frame::{DeformationMap, DepthFrame};
use serde::{Deserialize, Serialize};

/// The undeformed membrane as one camera sees it: the per-pixel mean of N frames.
///
/// Each pixel averages only its valid samples (see [`super::is_valid_depth`]); the number of
/// them is kept in [`Reference::valid_count`], and a pixel never valid (or valid fewer times than
/// [`Reference::capture_min_valid`] asks) is `NaN` in [`Reference::depth_m`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawReference")]
pub struct Reference {
    frame_id: String,
    width: usize,
    height: usize,
    frames: usize,
    #[serde(with = "nan_as_null")]
    depth_m: Vec<f32>,
    valid_count: Vec<u32>,
}

/// A reference as read from a file, before its sizes are checked.
#[derive(Deserialize)]
struct RawReference {
    frame_id: String,
    width: usize,
    height: usize,
    frames: usize,
    #[serde(with = "nan_as_null")]
    depth_m: Vec<f32>,
    valid_count: Vec<u32>,
}

impl TryFrom<RawReference> for Reference {
    type Error = Error;

    fn try_from(raw: RawReference) -> Result<Self> {
        let expected = raw.width.saturating_mul(raw.height);
        for (what, got) in [
            ("reference depth", raw.depth_m.len()),
            ("reference valid counts", raw.valid_count.len()),
        ] {
            if got != expected {
                return Err(Error::SizeMismatch {
                    what: format!("{what} of {}", raw.frame_id),
                    expected,
                    got,
                });
            }
        }
        Ok(Reference {
            frame_id: raw.frame_id,
            width: raw.width,
            height: raw.height,
            frames: raw.frames,
            depth_m: raw.depth_m,
            valid_count: raw.valid_count,
        })
    }
}

impl Reference {
    /// The mean of `frames`, per pixel, over the frames in which that pixel is valid.
    ///
    /// Errors: no frames, frames of different sizes or frame ids, inconsistent buffers, or not a
    /// single pixel valid in any frame.
    pub fn capture(frames: &[DepthFrame]) -> Result<Reference> {
        Self::capture_min_valid(frames, 1)
    }

    /// As [`Reference::capture`], but a pixel valid in fewer than `min_valid` frames is `NaN`
    /// (its count is still recorded): flickering pixels at grazing angles are left out.
    pub fn capture_min_valid(frames: &[DepthFrame], min_valid: usize) -> Result<Reference> {
        let Some(first) = frames.first() else {
            return Err(Error::InvalidParameter {
                field: "reference frames".to_owned(),
                reason: "no frames to average".to_owned(),
            });
        };
        if min_valid == 0 || min_valid > frames.len() {
            return Err(Error::InvalidParameter {
                field: "min_valid".to_owned(),
                reason: format!("{min_valid} is not in 1..={}", frames.len()),
            });
        }
        let n = first.depth_m.len();
        let mut sum = vec![0.0f64; n];
        let mut count = vec![0u32; n];
        for frame in frames {
            check_frame(frame)?;
            if (frame.width, frame.height) != (first.width, first.height) {
                return Err(Error::ShapeMismatch {
                    what: format!("reference frame {} (seq {})", frame.frame_id, frame.seq),
                    expected_width: first.width,
                    expected_height: first.height,
                    got_width: frame.width,
                    got_height: frame.height,
                });
            }
            if frame.frame_id != first.frame_id {
                return Err(Error::InvalidFrame {
                    frame_id: frame.frame_id.clone(),
                    reason: format!(
                        "reference mixes frames of {} and {}",
                        first.frame_id, frame.frame_id
                    ),
                });
            }
            for ((s, c), &d) in sum.iter_mut().zip(count.iter_mut()).zip(&frame.depth_m) {
                if is_valid_depth(d) {
                    *s += f64::from(d);
                    *c += 1;
                }
            }
        }
        let min_valid = u32::try_from(min_valid).unwrap_or(u32::MAX);
        let depth_m: Vec<f32> = sum
            .iter()
            .zip(&count)
            .map(|(&s, &c)| {
                if c >= min_valid {
                    (s / f64::from(c)) as f32
                } else {
                    f32::NAN
                }
            })
            .collect();
        if !depth_m.iter().any(|d| d.is_finite()) {
            return Err(Error::InvalidFrame {
                frame_id: first.frame_id.clone(),
                reason: format!(
                    "no pixel is valid in at least {min_valid} of {} reference frames",
                    frames.len()
                ),
            });
        }
        Ok(Reference {
            frame_id: first.frame_id.clone(),
            width: first.width,
            height: first.height,
            frames: frames.len(),
            depth_m,
            valid_count: count,
        })
    }

    /// A reference from a known depth image (a simulator's rest shape, a saved reference):
    /// one sample per valid pixel.
    pub fn from_depth(
        frame_id: impl Into<String>,
        width: usize,
        height: usize,
        depth_m: Vec<f32>,
    ) -> Result<Reference> {
        let frame = DepthFrame::new(frame_id, width, height, depth_m)?;
        Self::capture(std::slice::from_ref(&frame))
    }

    /// The optical frame of the camera the reference was captured from.
    pub fn frame_id(&self) -> &str {
        &self.frame_id
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of frames averaged.
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// Mean z-depth per pixel in metres, row-major; `NaN` where never (or too rarely) valid.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth_m
    }

    /// Number of valid samples per pixel, row-major.
    pub fn valid_count(&self) -> &[u32] {
        &self.valid_count
    }

    /// Number of pixels with a finite reference depth.
    pub fn valid_pixels(&self) -> usize {
        self.depth_m.iter().filter(|d| d.is_finite()).count()
    }
}

/// The deformation of `frame` against `reference`: reference depth minus measured depth, metres.
///
/// Sign: a membrane pushed towards its camera (inwards, by a grasped tool) is closer than its
/// reference, so its deformation is **positive**; a bulge outwards is negative. A pixel is `NaN`
/// where the reference or the measurement is invalid.
///
/// Errors: `frame` differs from the reference in size or frame id, or its buffers are
/// inconsistent.
pub fn deformation(reference: &Reference, frame: &DepthFrame) -> Result<DeformationMap> {
    let mut out = DeformationMap {
        width: 0,
        height: 0,
        data_m: Vec::with_capacity(reference.depth_m.len()),
    };
    deformation_into(reference, frame, &mut out)?;
    Ok(out)
}

/// [`deformation`] into an existing map, reusing its buffer.
pub fn deformation_into(
    reference: &Reference,
    frame: &DepthFrame,
    out: &mut DeformationMap,
) -> Result<()> {
    check_frame(frame)?;
    if (frame.width, frame.height) != (reference.width, reference.height) {
        return Err(Error::ShapeMismatch {
            what: format!(
                "frame {} (seq {}) against its reference",
                frame.frame_id, frame.seq
            ),
            expected_width: reference.width,
            expected_height: reference.height,
            got_width: frame.width,
            got_height: frame.height,
        });
    }
    if frame.frame_id != reference.frame_id {
        return Err(Error::InvalidFrame {
            frame_id: frame.frame_id.clone(),
            reason: format!("reference was captured from {}", reference.frame_id),
        });
    }
    out.width = frame.width;
    out.height = frame.height;
    out.data_m.clear();
    out.data_m.extend(
        reference
            .depth_m
            .iter()
            .zip(&frame.depth_m)
            .map(|(&r, &d)| {
                // The reference is finite exactly where it is valid.
                if r.is_finite() && is_valid_depth(d) {
                    r - d
                } else {
                    f32::NAN
                }
            }),
    );
    Ok(())
}

/// Serde for `f32` buffers with `NaN`s in formats that have none (JSON): `NaN` is `null`.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(values: &[f32], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(values.iter().map(|v| v.is_finite().then_some(*v)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let values = Vec::<Option<f32>>::deserialize(d)?;
        Ok(values.into_iter().map(|v| v.unwrap_or(f32::NAN)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(data: Vec<f32>) -> DepthFrame {
        DepthFrame::new("cam", 3, 2, data).unwrap()
    }

    #[test]
    fn mean_skips_invalid_samples_and_counts_them() {
        let nan = f32::NAN;
        let frames = [
            frame(vec![1.0, nan, 3.0, 0.0, nan, 1.0]),
            frame(vec![3.0, nan, 5.0, 2.0, nan, f32::INFINITY]),
            frame(vec![2.0, nan, 4.0, 4.0, nan, -1.0]),
        ];
        let r = Reference::capture(&frames).unwrap();
        assert_eq!(r.valid_count(), &[3, 0, 3, 2, 0, 1]);
        let d = r.depth_m();
        assert!((d[0] - 2.0).abs() < 1e-6 && (d[2] - 4.0).abs() < 1e-6);
        assert!((d[3] - 3.0).abs() < 1e-6 && (d[5] - 1.0).abs() < 1e-6);
        assert!(d[1].is_nan() && d[4].is_nan());
        assert_eq!((r.frame_count(), r.valid_pixels()), (3, 4));

        let strict = Reference::capture_min_valid(&frames, 3).unwrap();
        assert!(strict.depth_m()[3].is_nan() && strict.depth_m()[5].is_nan());
        assert_eq!(strict.valid_count()[3], 2);
    }

    #[test]
    fn bad_reference_inputs_are_errors() {
        assert!(matches!(
            Reference::capture(&[]),
            Err(Error::InvalidParameter { .. })
        ));
        let all_nan = frame(vec![f32::NAN; 6]);
        assert!(matches!(
            Reference::capture(&[all_nan]),
            Err(Error::InvalidFrame { .. })
        ));
        let other = DepthFrame::new("cam", 2, 3, vec![1.0; 6]).unwrap();
        assert!(matches!(
            Reference::capture(&[frame(vec![1.0; 6]), other]),
            Err(Error::ShapeMismatch { .. })
        ));
        let other_cam = DepthFrame::new("other", 3, 2, vec![1.0; 6]).unwrap();
        assert!(matches!(
            Reference::capture(&[frame(vec![1.0; 6]), other_cam]),
            Err(Error::InvalidFrame { .. })
        ));
        assert!(Reference::capture_min_valid(&[frame(vec![1.0; 6])], 2).is_err());
    }

    #[test]
    fn deformation_is_reference_minus_measured() {
        let nan = f32::NAN;
        let r = Reference::capture(&[frame(vec![0.04, 0.04, nan, 0.04, 0.04, 0.04])]).unwrap();
        // Pushed 3 mm in, 1 mm out, invalid reference, invalid measurement, zero, unchanged.
        let m = deformation(&r, &frame(vec![0.037, 0.041, 0.03, nan, 0.0, 0.04])).unwrap();
        assert!((m.data_m[0] - 0.003).abs() < 1e-6);
        assert!((m.data_m[1] + 0.001).abs() < 1e-6);
        assert!(m.data_m[2].is_nan() && m.data_m[3].is_nan() && m.data_m[4].is_nan());
        assert_eq!(m.data_m[5], 0.0);
    }

    #[test]
    fn deformation_checks_shape_and_camera() {
        let r = Reference::capture(&[frame(vec![0.04; 6])]).unwrap();
        let wrong = DepthFrame::new("cam", 6, 1, vec![0.04; 6]).unwrap();
        assert!(matches!(
            deformation(&r, &wrong),
            Err(Error::ShapeMismatch { .. })
        ));
        let other = DepthFrame::new("right", 3, 2, vec![0.04; 6]).unwrap();
        assert!(matches!(
            deformation(&r, &other),
            Err(Error::InvalidFrame { .. })
        ));
    }

    #[test]
    fn reference_serde_round_trip() {
        let r = Reference::from_depth("cam", 3, 2, vec![0.04, f32::NAN, 0.05, 0.04, 0.04, 0.04])
            .unwrap();
        let json = serde_json::to_string(&r).unwrap();
        let back: Reference = serde_json::from_str(&json).unwrap();
        assert_eq!(back.valid_count(), r.valid_count());
        assert_eq!(back.frame_id(), "cam");
        // JSON has no NaN: invalid pixels travel as `null` and come back as NaN.
        assert!(json.contains("null"));
        assert!(back.depth_m()[1].is_nan());
        assert_eq!(back.depth_m()[0], 0.04);
        let truncated = json.replace("[0.04,null,", "[null,");
        assert!(serde_json::from_str::<Reference>(&truncated).is_err());
    }
}
