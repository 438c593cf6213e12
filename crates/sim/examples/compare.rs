//! Runs the sensor comparison and prints its curves and observations.
use membrane_sim::experiments::compare_sensors::{CompareConfig, run};

fn main() -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let report = run(&CompareConfig::default())?;
    for r in [&report.soft_bubble, &report.gelslim] {
        println!("== {} {:?}", r.preset, r.summary);
        for (name, samples) in [("pressing", &r.pressing), ("tangential", &r.tangential)] {
            for s in samples {
                println!(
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
        println!("{} {o}", if ok { "OK  " } else { "FAIL" });
    }
    println!("{:?}", t0.elapsed());
    Ok(())
}
