//! Runs the sensor comparison and prints its curves and observations.
use membrane_output::outln;
use membrane_sim::experiments::compare_sensors::{self, CompareConfig};

fn run() -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let report = compare_sensors::run(&CompareConfig::default())?;
    for r in [&report.soft_bubble, &report.gelslim] {
        outln!("== {} {:?}", r.preset, r.summary);
        for (name, samples) in [("pressing", &r.pressing), ("tangential", &r.tangential)] {
            for s in samples {
                outln!(
                    "{name} d {:.0} mm F {:.2} N def {:.3} mm ang {:.1} deg slip {} slide {}",
                    s.displacement_m * 1e3,
                    s.force_n,
                    s.deformation_m * 1e3,
                    s.tool_angle_deg,
                    s.slipping,
                    s.env_sliding
                );
            }
        }
    }
    for (o, ok) in report.observations() {
        outln!("{} {o}", if ok { "OK  " } else { "FAIL" });
    }
    outln!("{:?}", t0.elapsed());
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
