//! `quadd emulate --pty`: the link crate's vehicle emulator behind a pseudo-terminal, for
//! flying `quadd --hardware` ([`crate::hardware`]) without a vehicle.

use std::io::Write as _;
use std::time::{Duration, Instant};

use quadd_link::{Emulator, EmulatorConfig, Normalization};

use crate::config::Config;
use crate::run::{DaemonError, Outcome};

/// `quadd emulate --pty`: runs the vehicle emulator on a new pty, prints the device path, and
/// serves until SIGINT/SIGTERM.
pub fn emulate(pty: bool) -> Result<Outcome, DaemonError> {
    if !pty {
        return Err(DaemonError::Usage(
            "`quadd emulate` serves on a pseudo-terminal only: use `quadd emulate --pty`".into(),
        ));
    }
    let config = Config::default();
    crate::signals::install().map_err(|source| DaemonError::Io {
        what: "installing the SIGINT/SIGTERM handler".into(),
        source,
    })?;
    let emulator = Emulator::spawn_pty(EmulatorConfig {
        params: config.vehicle,
        normalization: Normalization::from_params(&config.vehicle),
        seed: config.sim.seed,
        ..EmulatorConfig::default()
    })
    .map_err(|e| DaemonError::Usage(format!("cannot start the emulator: {e}")))?;
    let path = emulator
        .device_path()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{path}");
        let _ = writeln!(
            out,
            "quadd emulate: vehicle emulator (1 kHz plant, MAVLink 2) on {path}; fly it with \
             `quadd --hardware {path}`; Ctrl-C stops"
        );
        let _ = out.flush();
    }
    let mut last_print = Instant::now();
    while crate::signals::stop_requested().is_none() {
        std::thread::sleep(Duration::from_millis(50));
        if last_print.elapsed() >= Duration::from_secs(5) {
            last_print = Instant::now();
            let s = emulator.status();
            println!(
                "  t {:.1} s  armed {}  altitude {:.2} m  setpoints {}  host heartbeats {}{}",
                s.t_s,
                s.armed,
                -s.state[2],
                s.setpoints_received,
                s.host_heartbeats,
                if s.command_timed_out {
                    "  (command timeout: motors idle)"
                } else {
                    ""
                }
            );
        }
    }
    emulator.stop();
    Ok(Outcome::Success)
}
