//! Is a pivoting action's in-hand turn a smooth, path-consistent function of the action? From
//! the same cloned world, one random action is run three ways: whole, whole again, and as two
//! halves along the same path; then nudged by 1 mm along the grasp plane's horizontal and 1 deg.
//! Prints how far the true in-hand angles differ (issue 26: does the world jump where physics
//! is smooth?). `cargo run --release -p membrane-sim --example action_smoothness [EPISODES]`.
//!
//! The start state is the throughput bench's probe on the table
//! ([`StartState::ProbeOnTable`]); two random actions move it away from the start, the third is
//! the one compared. Widths are drawn from 12-40 mm, where the 7 mm probe is gripped (pivoting
//! collection's floor, `[collect] min_squeeze_m`).
use membrane_core::GripperAction;
use membrane_sim::World;
use membrane_sim::experiments::random_actions::{StartState, random_actions};
use membrane_tasks::TaskName;

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Start states (episodes).
    #[arg(default_value_t = 40)]
    episodes: u64,
}

/// The true in-hand angle, degrees; `None` without a held tool.
fn theta_deg(world: &World) -> Option<f64> {
    world
        .ground_truth()
        .in_hand
        .map(|q| q.theta_rad.to_degrees())
}

/// `a - b` wrapped into (-180, 180] degrees, absolute.
fn angle_gap_deg(a: f64, b: f64) -> f64 {
    ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs()
}

/// Runs `actions` on a clone of `world`; `None` if one stops short or the tool drops.
fn run(world: &World, actions: &[GripperAction]) -> anyhow::Result<Option<f64>> {
    let mut w = world.clone();
    for a in actions {
        if w.execute(*a)?.failed || w.dropped() {
            return Ok(None);
        }
    }
    Ok(theta_deg(&w))
}

/// Median, p90 and largest of `v`.
fn spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (at(0.5), at(0.9), at(1.0))
}

fn main() -> anyhow::Result<()> {
    let episodes = <Args as clap::Parser>::parse().episodes;
    let bounds = TaskName::Pivoting.action_bounds()?;
    let (lo_w, hi_w) = (0.012, bounds.high().grasp_width_m);
    let (mut turns, mut repeat, mut split, mut nudge) = (vec![], vec![], vec![], vec![]);
    for episode in 0..episodes {
        let mut world = StartState::ProbeOnTable.world(episode)?;
        let actions: Vec<GripperAction> = random_actions(&bounds, 3, 77 + episode)
            .into_iter()
            .map(|a| {
                let t = (a.grasp_width_m - bounds.low().grasp_width_m)
                    / (bounds.high().grasp_width_m - bounds.low().grasp_width_m);
                GripperAction::new(lo_w + t * (hi_w - lo_w), a.dy_m, a.dz_m, a.dphi_rad)
            })
            .collect();
        let mut held = true;
        for a in &actions[..2] {
            held &= !world.execute(*a)?.failed && !world.dropped();
        }
        let (Some(theta0), true) = (theta_deg(&world), held) else {
            continue;
        };
        let a = actions[2];
        let w0 = world.width_m();
        let half = |w: f64| GripperAction::new(w, 0.5 * a.dy_m, 0.5 * a.dz_m, 0.5 * a.dphi_rad);
        let nudged = GripperAction::new(
            a.grasp_width_m,
            a.dy_m + 0.001,
            a.dz_m,
            a.dphi_rad + 1f64.to_radians(),
        );
        let (Some(whole), Some(again), Some(halves)) = (
            run(&world, &[a])?,
            run(&world, &[a])?,
            run(
                &world,
                &[half(0.5 * (w0 + a.grasp_width_m)), half(a.grasp_width_m)],
            )?,
        ) else {
            continue;
        };
        turns.push(angle_gap_deg(whole, theta0));
        repeat.push(angle_gap_deg(whole, again));
        split.push(angle_gap_deg(whole, halves));
        if let Some(n) = run(&world, &[nudged])? {
            nudge.push(angle_gap_deg(whole, n));
        }
    }
    anyhow::ensure!(!turns.is_empty(), "no action completed");
    let n = turns.len();
    for (what, v) in [
        ("|turn| of the action", turns),
        ("whole, run again", repeat),
        ("whole against two halves", split),
        ("nudged 1 mm and 1 deg", nudge),
    ] {
        let (m, p90, max) = spread(v);
        println!("{what:26} deg: median {m:.3}, p90 {p90:.3}, max {max:.3}");
    }
    println!("({n} actions compared)");
    Ok(())
}
