//! Random transitions of both tasks (the paper's action spaces): transitions per second and
//! what the equilibrium solver did. `cargo run --release -p membrane-sim --example throughput [N]`.
use membrane_sim::experiments::random_actions::{Task, run_transitions};

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args().nth(1).map_or(Ok(200), |a| a.parse())?;
    for task in [Task::Drawing, Task::Pivoting] {
        let mut total = std::time::Duration::ZERO;
        let (mut transitions, mut failed, mut drops, mut descents, mut solves, mut splits) =
            (0, 0, 0, 0, 0, 0);
        let mut worst: f64 = 0.0;
        let mut episode = 0u64;
        while transitions < n {
            let mut world = task.start(episode)?;
            let actions = task.random_actions(5.min(n - transitions), 1000 + episode);
            let t = std::time::Instant::now();
            let reports = run_transitions(&mut world, &actions)?;
            total += t.elapsed();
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
             worst residual {worst:.2e} N",
            total.as_secs_f64(),
            transitions as f64 / total.as_secs_f64(),
            solves as f64 / transitions as f64,
        );
    }
    Ok(())
}
