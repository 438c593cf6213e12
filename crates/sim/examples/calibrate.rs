//! Prints the membrane calibration table of `docs/simulator.md` for the soft-bubble preset.
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_output::outln;
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::{SimConfig, World};

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// The membrane grid spacing, metres (default: the preset's).
    grid_spacing_m: Option<String>,
}

fn run() -> anyhow::Result<()> {
    let mut cfg = SimConfig::soft_bubble()?;
    if let Some(h) = <Args as clap::Parser>::parse().grid_spacing_m {
        // Parsed here rather than by clap: a bad value is a user error of this crate's form
        // (`error: ...`, status 1), which the example's test keeps.
        cfg.membrane.grid_spacing_m = h
            .parse()
            .map_err(|e| anyhow::anyhow!("grid spacing {h:?} (metres) is not a number: {e}"))?;
    }
    let gripper = GripperModel::load_default()?;
    for theta in [0.0, std::f64::consts::FRAC_PI_2] {
        outln!("theta {theta}");
        for squeeze in [0.004, 0.008, 0.012] {
            let mut world = World::new(cfg.clone(), gripper.clone(), 1)?;
            let r = 0.007;
            let gap = 2.0 * r - 2.0 * squeeze;
            let width = (gap - gripper.apex_gap_at_zero_width_m) / gripper.apex_gap_per_width;
            let t0 = std::time::Instant::now();
            world.place_tool(
                ToolBuilder::cylinder("m", 0.2, r).mass_kg(0.02).build()?,
                width,
                InHandPose::new(0.0, 0.0, theta),
            );
            let s = world.membrane(Side::Left).stats();
            outln!(
                "squeeze {:.0} mm: in {:.2} mm bulge {:.2} mm grip {:.2} N gas {:.2} kPa patch {:.2} cm2 sweeps {} ({:?})",
                squeeze * 1e3,
                s.max_inward_m * 1e3,
                s.max_bulge_m * 1e3,
                s.grip_n,
                s.gas_rise_pa / 1e3,
                s.patch_area_m2 * 1e4,
                s.sweeps,
                t0.elapsed()
            );
        }
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
