//! How well the observation model perceived the in-hand pose in a collected dataset: per tool,
//! the estimate's angle and position error against the simulator's truth and the agreement of
//! its contact flag with the true contact, over every labelled state.
//!
//! The collection summary (`cargo xtask collect`, `FILE.summary.json`) feeds every state `t`
//! and `t+1` of the file into a [`PerceptionSummary`] and writes [`PerceptionSummary::report`];
//! the figures the observation model is held to (`docs/observation.md`) are
//! [`PerceptionTargets::default`].

use membrane_core::math::wrap_angle;
use serde::Serialize;
use std::collections::BTreeMap;

/// One labelled state: the estimate the dataset recorded and the simulator's truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionSample {
    /// The estimate `(y, z, theta)` (m, m, rad), `None` when the model gave none.
    pub estimate: Option<[f64; 3]>,
    /// The model's contact flag.
    pub estimate_in_contact: bool,
    /// The true in-hand pose `(y, z, theta)`.
    pub truth: [f64; 3],
    /// The tool truly touched the environment.
    pub truth_contact: bool,
}

/// Median, 90th and 99th percentile (linear interpolation between order statistics, as
/// numpy's default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// The `q`-quantile (`0..=1`) of sorted values, linearly interpolated; `NaN` when empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

impl Spread {
    /// The spread of `values` (sorted here; non-finite values are left out).
    pub fn of(values: &mut Vec<f64>) -> Self {
        values.retain(|v| v.is_finite());
        values.sort_by(f64::total_cmp);
        Self {
            median: quantile_sorted(values, 0.5),
            p90: quantile_sorted(values, 0.9),
            p99: quantile_sorted(values, 0.99),
        }
    }
}

/// One tool's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerceptionStats {
    /// Labelled states with a held tool.
    pub states: usize,
    /// Of them, states without an estimate.
    pub no_estimate: usize,
    /// |angle error| over the states with an estimate, degrees.
    pub angle_error_deg: Spread,
    /// Position error `|(y, z)|`, millimetres.
    pub position_error_mm: Spread,
    /// Fraction of the states with an estimate whose contact flag equals the truth.
    pub contact_agreement: f64,
    /// How far the worst figure is from its target ([`PerceptionTargets::shortfall`]).
    pub shortfall: f64,
}

/// The figures the estimate is held to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerceptionTargets {
    /// Angle error median, degrees.
    pub angle_median_deg: f64,
    /// Angle error p90, degrees.
    pub angle_p90_deg: f64,
    /// Angle error p99, degrees.
    pub angle_p99_deg: f64,
    /// Position error p90, millimetres.
    pub position_p90_mm: f64,
    /// Least contact agreement.
    pub contact_agreement: f64,
}

impl Default for PerceptionTargets {
    /// Issue 25's figures: 2 / 5 / 15 deg, 3 mm, 0.9.
    fn default() -> Self {
        Self {
            angle_median_deg: 2.0,
            angle_p90_deg: 5.0,
            angle_p99_deg: 15.0,
            position_p90_mm: 3.0,
            contact_agreement: 0.9,
        }
    }
}

impl PerceptionTargets {
    /// The largest ratio of a figure to its target (for the contact agreement, of the
    /// disagreement to the allowed disagreement): at most 1 when every target is met.
    pub fn shortfall(&self, s: &PerceptionStats) -> f64 {
        let a = &s.angle_error_deg;
        [
            a.median / self.angle_median_deg,
            a.p90 / self.angle_p90_deg,
            a.p99 / self.angle_p99_deg,
            s.position_error_mm.p90 / self.position_p90_mm,
            (1.0 - s.contact_agreement) / (1.0 - self.contact_agreement).max(1e-9),
        ]
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
    }
}

/// Per tool, every labelled state of a file.
#[derive(Debug, Clone, Default)]
pub struct PerceptionSummary {
    tools: BTreeMap<String, Vec<PerceptionSample>>,
}

impl PerceptionSummary {
    /// An empty summary.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one state of `tool`.
    pub fn add(&mut self, tool: &str, sample: PerceptionSample) {
        self.tools.entry(tool.to_owned()).or_default().push(sample);
    }

    /// Whether no state was added.
    pub fn is_empty(&self) -> bool {
        self.tools.is_empty()
    }

    /// Each tool's figures against `targets`.
    pub fn stats(&self, targets: &PerceptionTargets) -> BTreeMap<String, PerceptionStats> {
        self.tools
            .iter()
            .map(|(name, samples)| (name.clone(), tool_stats(samples, targets)))
            .collect()
    }

    /// The report against the default targets (serialised into the collection summary).
    pub fn report(&self) -> PerceptionReport {
        let targets = PerceptionTargets::default();
        let tools = self.stats(&targets);
        let worst_tool = worst_of(&tools).cloned();
        PerceptionReport {
            targets,
            tools,
            worst_tool,
        }
    }
}

/// The name of the tool with the largest shortfall.
fn worst_of(stats: &BTreeMap<String, PerceptionStats>) -> Option<&String> {
    stats
        .iter()
        .max_by(|a, b| a.1.shortfall.total_cmp(&b.1.shortfall))
        .map(|(name, _)| name)
}

/// What the collection summary records: `{"targets": .., "tools": {name: stats},
/// "worst_tool": name}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PerceptionReport {
    /// The targets the shortfall is measured against.
    pub targets: PerceptionTargets,
    /// Per tool figures.
    pub tools: BTreeMap<String, PerceptionStats>,
    /// The tool with the largest shortfall, `None` when there are no tools.
    pub worst_tool: Option<String>,
}

fn tool_stats(samples: &[PerceptionSample], targets: &PerceptionTargets) -> PerceptionStats {
    let (mut ang, mut pos) = (Vec::new(), Vec::new());
    let (mut agree, mut with) = (0usize, 0usize);
    for s in samples {
        let Some(e) = s.estimate else { continue };
        ang.push(wrap_angle(e[2] - s.truth[2]).abs().to_degrees());
        pos.push(1e3 * (e[0] - s.truth[0]).hypot(e[1] - s.truth[1]));
        with += 1;
        agree += usize::from(s.estimate_in_contact == s.truth_contact);
    }
    let mut out = PerceptionStats {
        states: samples.len(),
        no_estimate: samples.len() - with,
        angle_error_deg: Spread::of(&mut ang),
        position_error_mm: Spread::of(&mut pos),
        contact_agreement: if with == 0 {
            f64::NAN
        } else {
            agree as f64 / with as f64
        },
        shortfall: 0.0,
    };
    out.shortfall = targets.shortfall(&out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The figures of a crafted file recomputed here another way: errors written down by
    /// hand, quantiles from the order statistics' definition.
    #[test]
    fn the_figures_agree_with_an_independent_computation() {
        let mut s = PerceptionSummary::new();
        // Tool "a": angle errors 0, 1, ..., 10 deg (one with the estimate a full turn off, one
        // across the +-pi seam), position errors 0..10 mm along y, contact right in 8 of 11.
        for k in 0..=10 {
            let truth_theta = if k == 3 { 3.1 } else { 0.2 };
            let err = (k as f64).to_radians();
            let est_theta = if k == 3 {
                truth_theta + err - std::f64::consts::TAU
            } else {
                truth_theta - err
            };
            s.add(
                "a",
                PerceptionSample {
                    estimate: Some([0.01 + 1e-3 * k as f64, -0.002, est_theta]),
                    estimate_in_contact: k < 8,
                    truth: [0.01, -0.002, truth_theta],
                    truth_contact: true,
                },
            );
        }
        // Tool "b": one state without an estimate, two within every target.
        s.add(
            "b",
            PerceptionSample {
                estimate: None,
                estimate_in_contact: false,
                truth: [0.0; 3],
                truth_contact: false,
            },
        );
        for k in 0..2 {
            s.add(
                "b",
                PerceptionSample {
                    estimate: Some([0.0, 0.001 * k as f64, 0.01 * k as f64]),
                    estimate_in_contact: false,
                    truth: [0.0; 3],
                    truth_contact: false,
                },
            );
        }
        let report = s.report();
        let a = &report.tools["a"];
        assert_eq!((a.states, a.no_estimate), (11, 0));
        // Eleven values 0..10: the median is the 6th (5), p90 at rank 9 (9), p99 at rank 9.9.
        let close = |x: f64, y: f64| (x - y).abs() < 1e-9;
        assert!(close(a.angle_error_deg.median, 5.0), "{a:?}");
        assert!(close(a.angle_error_deg.p90, 9.0), "{a:?}");
        assert!(close(a.angle_error_deg.p99, 9.9), "{a:?}");
        assert!(close(a.position_error_mm.median, 5.0), "{a:?}");
        assert!(close(a.position_error_mm.p90, 9.0), "{a:?}");
        assert!(close(a.contact_agreement, 8.0 / 11.0), "{a:?}");
        // Shortfall: the worst of 5/2, 9/5, 9.9/15, 9/3 and (3/11)/0.1: the position's 3.
        assert!(close(a.shortfall, 3.0), "{a:?}");
        let b = &report.tools["b"];
        assert_eq!((b.states, b.no_estimate), (3, 1));
        assert!(close(b.contact_agreement, 1.0));
        assert!(close(b.position_error_mm.median, 0.5));
        assert!(b.shortfall < 1.0, "{b:?}");
        assert_eq!(report.worst_tool.as_deref(), Some("a"));
    }

    #[test]
    fn quantiles_interpolate_as_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&v, 0.5), 2.5);
        assert!((quantile_sorted(&v, 0.9) - 3.7).abs() < 1e-12);
        assert!(quantile_sorted(&[], 0.5).is_nan());
    }
}
