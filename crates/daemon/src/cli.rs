//! The command line of `quadd` (pinned; docs/cli.md is generated from it), as clap definitions only; the logic lives
//! in [`crate::run`].

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use quadd_sim::scenario::ScenarioName;

/// The quadrotor control daemon of Zohar, Ailon & Guterman's two-mode controller.
///
/// Runs a simulated scenario (`--sim`), flies a vehicle over MAVLink (`--hardware`), replays a
/// log, or prints the default configuration. Every run publishes its topics on iceoryx2
/// (`quadd/<instance>/<topic>`) and writes an MCAP log.
///
/// Exit codes: 0 success; 1 the run failed its mission (failsafe, a control-law failure, a
/// vehicle that did not pass its pre-arm checks, replay mismatch); 2 bad arguments or
/// configuration (a `--camera` that delivers no first frame included: missing, not a video, an
/// HTTP error, a stream that stalls).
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
    /// Subcommands (replay, emulate, calibrate, pad, completions, man).
    #[command(subcommand)]
    pub command: Option<Command>,
    /// No live status line: --realtime and --hardware otherwise refresh one line on stderr
    /// (10 Hz) when it is a terminal.
    #[arg(long)]
    pub quiet: bool,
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

/// A scenario of `--sim`: [`ScenarioName`], the one scenario type of every front end, as a
/// command-line value with its one-line help.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScenarioArg(pub ScenarioName);

impl ScenarioArg {
    /// The scenario's name.
    pub fn name(self) -> &'static str {
        self.0.as_str()
    }
}

impl ValueEnum for ScenarioArg {
    fn value_variants<'a>() -> &'a [Self] {
        const ALL: [ScenarioArg; 5] = [
            ScenarioArg(ScenarioName::ALL[0]),
            ScenarioArg(ScenarioName::ALL[1]),
            ScenarioArg(ScenarioName::ALL[2]),
            ScenarioArg(ScenarioName::ALL[3]),
            ScenarioArg(ScenarioName::ALL[4]),
        ];
        &ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.0.as_str()).help(self.0.summary()))
    }
}

/// Options of `--sim` / `--hardware`; each overrides the configuration file. Which options go
/// with which mode is checked by [`crate::run::check_combination`] (exit 2).
#[derive(Debug, Clone, Default, Args)]
pub struct RunArgs {
    /// Scenario of --sim. Default: `sim.scenario` of the configuration, `landing`.
    #[arg(long, value_enum, value_name = "NAME")]
    pub scenario: Option<ScenarioArg>,
    /// Simulated duration [s], > 0 and at most 86400 (one day; default: the scenario's: 10,
    /// 20, 30 or 60 s).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Seed of every random stream (sensor noise).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Configuration file (TOML; see --print-config). Flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// MCAP log file (default: quadd-<scenario>.mcap in the current directory). --hardware also
    /// writes the raw MAVLink stream beside it as a .tlog (run.mcap: run.tlog).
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
    /// Camera of --hardware: a V4L2 device (/dev/videoN), a video file (played in real
    /// time) or a stream URL (http://, https://, rtsp://, ...: an IP camera, or the camera of
    /// `quadd emulate --camera-port`). Its calibration is `camera.calibration_file` (or
    /// --calibration), else the default camera (the emulator's synthetic one); the frames
    /// must have its size.
    #[arg(long, value_name = "DEVICE|FILE|URL")]
    pub camera: Option<String>,
    /// Camera calibration of --camera (OpenCV YAML as written by `quadd calibrate`);
    /// overrides `camera.calibration_file`.
    #[arg(long, value_name = "FILE.yaml")]
    pub calibration: Option<PathBuf>,
    /// Stream MAVLink to a ground station (QGroundControl, MAVProxy, pymavlink) over UDP:
    /// HEARTBEAT and SYS_STATUS at 1 Hz, ATTITUDE and LOCAL_POSITION_NED at 20 Hz,
    /// LANDING_TARGET at 10 Hz while the marker is seen; never blocks the loop (a full socket
    /// drops and counts). With `--sim --realtime` (hover, landing) and with `--hardware`, which
    /// also forwards every frame the vehicle sends.
    #[arg(long, value_name = "udp:HOST:PORT")]
    pub gcs: Option<String>,
}

/// Options of `quadd emulate`.
#[derive(Debug, Clone, Default, Args)]
pub struct EmulateArgs {
    /// Create a pseudo-terminal and serve on it.
    #[arg(long)]
    pub pty: bool,
    /// Serve the synthetic camera as MJPEG on http://127.0.0.1:PORT/stream.mjpg (0: any free
    /// port; the URL is printed).
    #[arg(long, value_name = "PORT")]
    pub camera_port: Option<u16>,
    /// Seed of the start offset and of the sensor and camera noise (default: `sim.seed`).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Configuration file (TOML; its `sim.*` sensor keys and `[vehicle]`, `[truth]`, `[camera]` and `[pad]` apply).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write the true touchdown (relative to the pad) as JSON on SIGINT/SIGTERM.
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Never send LOCAL_POSITION_NED (a vehicle without a position fix).
    #[arg(long)]
    pub no_local_position: bool,
    /// The autopilot to behave as (default: `link.autopilot` of the configuration): its flight
    /// modes and their rules (PX4 OFFBOARD only with a setpoint stream; ArduPilot GUIDED_NOGPS
    /// with the thrust field a climb rate unless GUID_OPTIONS bit 3), its attitude loop, its own
    /// take-off, land and precision landing (docs/hardware.md).
    #[arg(long, value_enum, value_name = "AUTOPILOT")]
    pub autopilot: Option<AutopilotArg>,
    /// No barometer: the vehicle sends no SCALED_PRESSURE and HIGHRES_IMU without pressure.
    #[arg(long)]
    pub no_barometer: bool,
    /// The emulated ArduCopter's GUID_OPTIONS (bit 3, value 8: SET_ATTITUDE_TARGET's thrust
    /// field is thrust, not a climb rate). Default 0.
    #[arg(long, value_name = "N")]
    pub guid_options: Option<u32>,
}

/// `--autopilot` of `quadd emulate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AutopilotArg {
    /// PX4 (v1.14 and later).
    Px4,
    /// ArduPilot (ArduCopter).
    Ardupilot,
    /// No flight modes: every setpoint is flown as it comes.
    Generic,
}

impl AutopilotArg {
    /// The link crate's autopilot.
    pub fn autopilot(self) -> quadd_link::Autopilot {
        match self {
            Self::Px4 => quadd_link::Autopilot::Px4,
            Self::Ardupilot => quadd_link::Autopilot::ArduPilot,
            Self::Generic => quadd_link::Autopilot::Generic,
        }
    }
}

/// Options of `quadd check`.
#[derive(Debug, Clone, Default, Args)]
pub struct CheckArgs {
    /// The vehicle's serial device, as for `quadd --hardware`.
    #[arg(long, value_name = "DEVICE")]
    pub hardware: String,
    /// Baud rate [bit/s].
    #[arg(long, value_name = "N")]
    pub baud: Option<u32>,
    /// The camera of the flight (device, file or URL), as for `quadd --hardware --camera`.
    #[arg(long, value_name = "DEVICE|FILE|URL")]
    pub camera: Option<String>,
    /// Camera calibration (OpenCV YAML); overrides `camera.calibration_file`.
    #[arg(long, value_name = "FILE.yaml")]
    pub calibration: Option<PathBuf>,
    /// Configuration file (TOML), as for the flight.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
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
    ///
    /// The landing simulation's vehicle, resting on its gear at a seeded offset (up to 1 m)
    /// from the pad. With --camera-port it also serves the synthetic downward camera rendered
    /// from the true state as MJPEG over HTTP (stdout line 2: `camera URL`). SIGINT/SIGTERM
    /// stop it, writing --summary.
    Emulate(EmulateArgs),
    /// Pre-flight check of a vehicle, never arms: link and ids, heartbeat, autopilot and mode,
    /// each telemetry stream's rate against what the flight needs, the link budget, the camera's
    /// frame rate and size against the calibration, the pad seen or not.
    ///
    /// Prints one table; exits 0 when ready, 1 when not (each failing check named), 2 on bad
    /// arguments or configuration.
    Check(CheckArgs),
    /// Flight review: one self-contained HTML page of plots from a quadd MCAP log.
    ///
    /// Exits 2 when FILE is unreadable or not an MCAP file.
    Report {
        /// The MCAP log (sim or hardware).
        #[arg(value_name = "FILE.mcap")]
        input: PathBuf,
        /// Output file (default: FILE with the extension .html).
        #[arg(short = 'o', long = "out", value_name = "FILE.html")]
        out: Option<PathBuf>,
    },
    /// MAVLink telemetry log (.tlog) to MCAP: one JSON topic per message (`/mavlink/NAME`),
    /// JSON Schemas from the ardupilotmega dialect, plus Foxglove `/pose`.
    ///
    /// Exits 2 when FILE is unreadable or holds no valid tlog record.
    Convert {
        /// The tlog (8-byte big-endian µs timestamp before each MAVLink 1 or 2 packet).
        #[arg(value_name = "FILE.tlog")]
        input: PathBuf,
        /// Output file (default: FILE with the extension .mcap).
        #[arg(short = 'o', long = "out", value_name = "FILE.mcap")]
        out: Option<PathBuf>,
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
    /// The configured landing pad as a sheet to print at 1:1 (SVG, PDF or PNG).
    ///
    /// Every marker of `[pad]` (dictionary, ids, sizes, positions) with OpenCV's own bits, its
    /// black square exactly `size_m`, pad north up, a white quiet zone, the touchdown cross, a
    /// 10 cm scale bar and a caption. Print at 100 % (no fit to page) and check the bar. Exits
    /// 2 on a bad configuration, extension or dpi.
    Pad {
        /// Configuration file (TOML; its `[pad]` section, else the default pad).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Output file; the extension chooses the format: .svg and .pdf in millimetres, .png
        /// at --dpi. Written to a temporary name and renamed when whole.
        #[arg(long, value_name = "FILE.svg|FILE.pdf|FILE.png")]
        out: PathBuf,
        /// Resolution of a .png output [dots per inch], 72 to 2400 (default 300).
        #[arg(long, value_name = "N")]
        dpi: Option<u32>,
    },
    /// Print a shell completion script for quadd on stdout.
    ///
    /// bash: `quadd completions bash > ~/.local/share/bash-completion/completions/quadd`;
    /// zsh: into a directory of `$fpath` as `_quadd`; fish: `~/.config/fish/completions/quadd.fish`.
    Completions {
        /// The shell.
        #[arg(value_enum, value_name = "SHELL")]
        shell: ShellArg,
    },
    /// Print the man page quadd(1) (roff) on stdout: `quadd man | man -l -`.
    Man,
    /// Regenerate the generated reference pages of docs/ (cli, configuration, log topics,
    /// shared memory) from the code: `quadd docs --out docs`.
    #[command(hide = true)]
    Docs {
        /// Folder to write the pages to.
        #[arg(long, value_name = "DIR", default_value = "docs")]
        out: PathBuf,
    },
}

/// The shells of `quadd completions`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ShellArg {
    /// GNU bash (with bash-completion).
    Bash,
    /// Z shell.
    Zsh,
    /// fish.
    Fish,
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
            &[
                "quadd",
                "emulate",
                "--pty",
                "--camera-port",
                "0",
                "--seed",
                "3",
                "--config",
                "c.toml",
                "--summary",
                "e.json",
                "--no-local-position",
            ],
            &["quadd", "convert", "f.tlog", "-o", "f.mcap"],
            &["quadd", "report", "f.mcap", "-o", "f.html"],
            &["quadd", "--print-config"],
            &["quadd", "--sim", "--realtime", "--quiet"],
            &["quadd", "completions", "bash"],
            &["quadd", "completions", "zsh"],
            &["quadd", "completions", "fish"],
            &["quadd", "man"],
            &["quadd", "docs", "--out", "d"],
            &["quadd", "pad", "--out", "p.svg"],
            &[
                "quadd", "pad", "--config", "c.toml", "--out", "p.png", "--dpi", "600",
            ],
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
            &["quadd", "emulate", "--pty", "--camera-port", "70000"],
            &["quadd", "emulate", "--pty", "--camera-port", "http"],
            &["quadd", "completions", "tcsh"],
            &["quadd", "pad"],
            &["quadd", "pad", "--out", "p.png", "--dpi", "-1"],
        ] {
            assert!(Cli::try_parse_from(args).is_err(), "{args:?}");
        }
    }
}
