//! The command line of `quadd` (DESIGN.md, pinned), as clap definitions only; the logic lives
//! in [`crate::run`].

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// quadd — quadrotor control daemon (Zohar, Ailon & Guterman's two-mode controller).
///
/// Runs a simulated scenario (`--sim`), flies a vehicle over MAVLink (`--hardware`), replays a
/// log, or prints the default configuration. Every run publishes its topics on iceoryx2
/// (`quadd/<instance>/<topic>`) and writes an MCAP log.
///
/// Exit codes: 0 success, 1 the run failed its mission (failsafe, diverged, replay mismatch),
/// 2 bad arguments or configuration.
#[derive(Debug, Clone, Parser)]
#[command(
    name = "quadd",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:\n  quadd --sim\n  quadd --sim --scenario example1 --log ex1.mcap \
                  --summary ex1.json\n  quadd --sim --realtime --instance bench\n  quadd replay \
                  ex1.mcap\n  quadd --print-config > quadd.toml"
)]
pub struct Cli {
    /// What to run.
    #[command(flatten)]
    pub mode: ModeArgs,
    /// Options of a run.
    #[command(flatten)]
    pub run: RunArgs,
    /// Subcommands (replay, emulate, calibrate).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// Exactly one of `--sim`, `--hardware`, `--print-config` (or a subcommand).
#[derive(Debug, Clone, Args)]
#[group(required = true, multiple = false)]
pub struct ModeArgs {
    /// Run a simulated scenario in lockstep (as fast as possible unless --realtime).
    #[arg(long)]
    pub sim: bool,
    /// Fly a vehicle over MAVLink on DEVICE with the flight stack of --sim (always real
    /// time; estimator on the vehicle's IMU and barometer plus the camera): pre-arm checks,
    /// arm, then the mission. With --camera the default scenario is `landing` (exit 0 on the
    /// marker); `--scenario hover` holds until Ctrl-C. The first Ctrl-C lands, the second
    /// disarms at once; link lost exits 1.
    #[arg(long, value_name = "DEVICE")]
    pub hardware: Option<String>,
    /// Print the full default configuration as TOML (with units) and exit.
    #[arg(long)]
    pub print_config: bool,
}

/// The scenarios of `--sim`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScenarioArg {
    /// Paper Example 1: attitude recovery from ξ(0) = [π/6, −π/6, 0] at z = −10 m, 10 s.
    Example1,
    /// Paper Example 2: torque pulse [2, 2, 0] N·m for 5–7 s, mode 1 only, 20 s.
    Example2,
    /// Paper Example 3: as Example 2, switching to mode 2 at 8 s (back to the origin), 20 s.
    Example3,
    /// Vision hover: take off, find the marker, hold 1.5 m above it (paper §6.3), 30 s.
    Hover,
    /// Vision-based landing from a seeded random start up to 1 m from the marker, 60 s (it stops 1 s after disarming).
    Landing,
}

impl ScenarioArg {
    /// The scenario's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Example1 => "example1",
            Self::Example2 => "example2",
            Self::Example3 => "example3",
            Self::Hover => "hover",
            Self::Landing => "landing",
        }
    }
}

/// Options of `--sim` / `--hardware`; each overrides the configuration file. Which options go
/// with which mode is checked by [`crate::run::check_combination`] (exit 2).
#[derive(Debug, Clone, Default, Args)]
pub struct RunArgs {
    /// Scenario of --sim. Default: `sim.scenario` of the configuration, `landing`.
    #[arg(long, value_enum, value_name = "NAME")]
    pub scenario: Option<ScenarioArg>,
    /// Simulated duration [s] (default: the scenario's: 10, 20, 30 or 60 s).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed of every random stream (sensor noise).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Configuration file (TOML; see --print-config). Flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// MCAP log file (default: quadd-<scenario>.mcap in the current directory).
    #[arg(long, value_name = "FILE.mcap")]
    pub log: Option<PathBuf>,
    /// iceoryx2 instance: services are quadd/<NAME>/<topic> (default: `default`).
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// Pace --sim on the wall clock (200 Hz absolute deadlines, SCHED_FIFO when permitted).
    #[arg(long)]
    pub realtime: bool,
    /// Write the run summary as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Baud rate of --hardware [bit/s].
    #[arg(long, value_name = "N")]
    pub baud: Option<u32>,
    /// Camera of --hardware: a V4L2 device (/dev/videoN) or a video file (played in real
    /// time). Its calibration is `vision.calibration_file` (or --calibration), else the
    /// default camera (the emulator's synthetic one); the frames must have its size.
    #[arg(long, value_name = "DEVICE|FILE")]
    pub camera: Option<String>,
    /// Camera calibration of --camera (OpenCV YAML as written by `quadd calibrate`);
    /// overrides `vision.calibration_file`.
    #[arg(long, value_name = "FILE.yaml")]
    pub calibration: Option<PathBuf>,
}

/// Subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum Command {
    /// Re-run the logged estimates through the controller and check the commands are identical.
    ///
    /// Prints the first mismatch and exits 1 if any.
    Replay {
        /// The MCAP log of a `quadd --sim` run.
        #[arg(value_name = "FILE.mcap")]
        log: PathBuf,
        /// Write the replay result as JSON.
        #[arg(long, value_name = "FILE.json")]
        summary: Option<PathBuf>,
    },
    /// Vehicle emulator speaking MAVLink; prints the device path to pass to --hardware.
    Emulate {
        /// Create a pseudo-terminal and serve on it.
        #[arg(long)]
        pty: bool,
    },
    /// Camera calibration from chessboard images, written as OpenCV YAML.
    Calibrate {
        /// Folder of chessboard images.
        #[arg(long, value_name = "DIR")]
        images: PathBuf,
        /// Inner corners of the board, COLSxROWS (e.g. 9x6).
        #[arg(long, value_name = "COLSxROWS")]
        board: String,
        /// Square size [m].
        #[arg(long, value_name = "METRES")]
        square: f64,
        /// Output file.
        #[arg(long, value_name = "FILE.yaml", default_value = "camera.yaml")]
        out: PathBuf,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn definitions_are_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn pinned_forms_parse() {
        for args in [
            &["quadd", "--sim"][..],
            &[
                "quadd",
                "--sim",
                "--scenario",
                "example3",
                "--duration",
                "2",
                "--seed",
                "4",
                "--config",
                "c.toml",
                "--log",
                "x.mcap",
                "--instance",
                "i",
                "--realtime",
                "--summary",
                "s.json",
            ],
            &[
                "quadd",
                "--hardware",
                "/dev/rfcomm0",
                "--baud",
                "57600",
                "--camera",
                "/dev/video0",
                "--calibration",
                "camera.yaml",
            ],
            &["quadd", "replay", "x.mcap", "--summary", "r.json"],
            &["quadd", "emulate", "--pty"],
            &["quadd", "--print-config"],
            &[
                "quadd",
                "calibrate",
                "--images",
                "d",
                "--board",
                "9x6",
                "--square",
                "0.025",
            ],
        ] {
            Cli::try_parse_from(args).unwrap_or_else(|e| panic!("{args:?}: {e}"));
        }
    }

    #[test]
    fn conflicting_or_missing_modes_are_usage_errors() {
        for args in [
            &["quadd"][..],
            &["quadd", "--sim", "--hardware", "/dev/x"],
            &["quadd", "--sim", "--scenario", "nope"],
        ] {
            assert!(Cli::try_parse_from(args).is_err(), "{args:?}");
        }
    }
}
