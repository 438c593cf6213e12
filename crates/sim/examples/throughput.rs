//! Random transitions of both tasks (the paper's action spaces): transitions per second and
//! what the equilibrium solver did. `cargo run --release -p membrane-sim --example throughput [N]`.
//!
//! Besides the wall-clock rate it prints the process CPU time spent in the transitions (Linux:
//! `/proc/self/stat`, all threads), whose inverse is the rate one idle core would give: on a
//! machine loaded by other work, wall-clock rates understate it.
use membrane_sim::experiments::random_actions::{StartState, random_actions, run_transitions};
use membrane_tasks::TaskName;

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Transitions per task.
    #[arg(default_value_t = 200)]
    n: usize,
}

fn main() -> anyhow::Result<()> {
    let n = <Args as clap::Parser>::parse().n;
    for (task, start) in [
        (TaskName::Drawing, StartState::MarkerOnBoard),
        (TaskName::Pivoting, StartState::ProbeOnTable),
    ] {
        let bounds = task.action_bounds()?;
        let mut total = std::time::Duration::ZERO;
        let (mut transitions, mut failed, mut drops, mut descents, mut solves, mut splits) =
            (0, 0, 0, 0, 0, 0);
        let mut worst: f64 = 0.0;
        let mut episode = 0u64;
        let mut cpu = 0.0;
        while transitions < n {
            let mut world = start.world(episode)?;
            let actions = random_actions(&bounds, 5.min(n - transitions), 1000 + episode);
            let t = std::time::Instant::now();
            let c = cpu_s();
            let reports = run_transitions(&mut world, &actions)?;
            total += t.elapsed();
            cpu += cpu_s().zip(c).map_or(0.0, |(b, a)| b - a);
            for r in &reports {
                transitions += 1;
                failed += usize::from(r.failed);
                drops += usize::from(r.dropped);
                descents += r.energy_descents;
                solves += r.solves;
                splits += r.splits;
                worst = worst.max(r.worst_residual_n);
            }
            if reports.len() < actions.len() {
                transitions += actions.len() - reports.len();
            }
            episode += 1;
        }
        println!(
            "{task:?}: {transitions} transitions in {:.2} s = {:.1}/s; {:.1} solves/transition, \
             {splits} splits, {descents} energy descents, {failed} failed, {drops} drops, \
             worst residual {worst:.2e} N; CPU {cpu:.2} s = {:.1}/s per core",
            total.as_secs_f64(),
            transitions as f64 / total.as_secs_f64(),
            solves as f64 / transitions as f64,
            transitions as f64 / cpu,
        );
    }
    Ok(())
}

/// User plus system CPU time of this process so far, seconds (`None` off Linux).
fn cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on every Linux configuration in use.
    Some(ticks / 100.0)
}
