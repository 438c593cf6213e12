//! `membrane netft-emulator`: serve the Net F/T RDT protocol on UDP from a constant wrench.

use anyhow::{Context, Result, bail};
use clap::Args;
use membrane_core::Wrench;
use membrane_core::math::Vector6;
use membrane_sensors::netft::{EmulatorConfig, FaultConfig, NetFtEmulator, WrenchSource};
use std::net::{SocketAddr, ToSocketAddrs};

/// Arguments of `membrane netft-emulator`.
#[derive(Debug, Args)]
pub struct NetftEmulatorArgs {
    /// UDP address to serve RDT on, `HOST:PORT` (a host name resolves to its first IPv4
    /// address, else its first address).
    #[arg(long, default_value = "127.0.0.1:49152", value_parser = parse_addr)]
    pub bind: SocketAddr,
    /// The wrench to stream, `FX,FY,FZ,TX,TY,TZ` in N and N m (default: zero).
    #[arg(long, value_parser = parse_wrench, allow_hyphen_values = true)]
    pub constant: Option<Wrench>,
    /// Records per second.
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// Also answer the calibration read over TCP on this address (the box uses port 49151).
    #[arg(long, value_parser = parse_addr)]
    pub calibration_bind: Option<SocketAddr>,
    /// Probability of dropping a datagram.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Probability of sending a datagram after the next one.
    #[arg(long, default_value_t = 0.0)]
    pub reorder: f64,
    /// Probability of a record with a non-zero status word.
    #[arg(long, default_value_t = 0.0)]
    pub bad_status: f64,
    /// Seed of the injected faults.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Resolves `HOST:PORT` (an address or a host name, as [`ToSocketAddrs`] does): the first IPv4
/// address, else the first address.
pub fn parse_addr(s: &str) -> Result<SocketAddr> {
    let addrs: Vec<SocketAddr> = s
        .to_socket_addrs()
        .with_context(|| format!("cannot resolve {s:?} (expected HOST:PORT)"))?
        .collect();
    addrs
        .iter()
        .find(|a| a.is_ipv4())
        .or(addrs.first())
        .copied()
        .with_context(|| format!("{s:?} resolves to no address"))
}

/// Parses `FX,FY,FZ,TX,TY,TZ`.
pub fn parse_wrench(s: &str) -> Result<Wrench> {
    let values: Vec<f64> = s
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("{v:?} is not a number"))
        })
        .collect::<Result<_>>()?;
    if values.len() != 6 {
        bail!(
            "expected 6 comma-separated values FX,FY,FZ,TX,TY,TZ, got {}",
            values.len()
        );
    }
    if values.iter().any(|v| !v.is_finite()) {
        bail!("wrench values must be finite");
    }
    Ok(Wrench::from_vector6(&Vector6::from_column_slice(&values)))
}

/// The emulator's config and source for these arguments.
pub fn config(args: &NetftEmulatorArgs) -> (EmulatorConfig, WrenchSource) {
    let config = EmulatorConfig {
        bind: args.bind,
        calibration_bind: args.calibration_bind,
        rate_hz: args.rate_hz,
        faults: FaultConfig {
            seed: args.seed,
            loss: args.loss,
            reorder: args.reorder,
            bad_status: args.bad_status,
            ..FaultConfig::default()
        },
        ..EmulatorConfig::default()
    };
    (
        config,
        WrenchSource::Constant(args.constant.unwrap_or_default()),
    )
}

/// Runs the emulator until the process is stopped.
pub fn run(args: &NetftEmulatorArgs) -> Result<()> {
    let (config, source) = config(args);
    let emulator = NetFtEmulator::spawn(config, source)
        .with_context(|| format!("starting the net f/t emulator on {}", args.bind))?;
    membrane_output::outln!("net f/t emulator: rdt on udp {}", emulator.local_addr());
    if let Some(tcp) = emulator.calibration_addr() {
        membrane_output::outln!("net f/t emulator: calibration on tcp {tcp}");
    }
    emulator.wait().context("net f/t emulator stopped")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use membrane_core::WrenchSensor;
    use membrane_sensors::netft::{NetFt, NetFtConfig};

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: NetftEmulatorArgs,
    }

    #[test]
    fn parses_a_constant_wrench() {
        let w = parse_wrench("1, -2.5,3,0.1,-0.2,0.3").unwrap();
        assert_eq!(w.force_n.y, -2.5);
        assert_eq!(w.torque_nm.z, 0.3);
        assert!(parse_wrench("1,2,3").is_err());
        assert!(parse_wrench("1,2,3,4,5,x").is_err());
        assert!(parse_wrench("1,2,3,4,5,inf").is_err());
    }

    #[test]
    fn host_names_resolve() {
        let cli = Cli::try_parse_from(["netft-emulator", "--bind", "localhost:49152"]).unwrap();
        assert_eq!(cli.args.bind.to_string(), "127.0.0.1:49152");
        let cli =
            Cli::try_parse_from(["netft-emulator", "--calibration-bind", "[::1]:49151"]).unwrap();
        assert_eq!(
            cli.args.calibration_bind.unwrap().to_string(),
            "[::1]:49151"
        );
        for bad in ["localhost", "localhost:99999"] {
            let e = Cli::try_parse_from(["netft-emulator", "--bind", bad])
                .err()
                .unwrap()
                .to_string();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn arguments_build_a_working_emulator() {
        let cli = Cli::try_parse_from([
            "netft-emulator",
            "--bind",
            "127.0.0.1:0",
            "--constant",
            "-1,2,-3,0.5,0,0",
        ])
        .unwrap();
        assert_eq!(cli.args.rate_hz, 1000.0);
        let (config, source) = config(&cli.args);
        let emulator = NetFtEmulator::spawn(config, source).unwrap();
        let mut ft = NetFt::connect(NetFtConfig::new(emulator.local_addr())).unwrap();
        let w = ft.read().unwrap().wrench;
        assert_eq!(w.force_n.x, -1.0);
        assert_eq!(w.torque_nm.x, 0.5);
        let defaults = Cli::try_parse_from(["netft-emulator"]).unwrap();
        assert_eq!(defaults.args.bind.to_string(), "127.0.0.1:49152");
        assert!(defaults.args.constant.is_none());
    }
}
