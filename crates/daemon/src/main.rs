//! `quadd` binary: parse the command line, run, map the result to the pinned exit codes
//! (0 success, 1 mission failed, 2 bad arguments or configuration).

use std::process::ExitCode;

use clap::Parser;
use quadd_daemon::cli::{Cli, Command};
use quadd_daemon::{Outcome, run};

/// The handlers go in before the shared libraries' static constructors (OpenCV's, TBB's,
/// libstdc++'s: 2–4 ms) and the Rust runtime's start-up: the dynamic loader calls an
/// executable's `.preinit_array` right after relocating, before any `.init_array`. `install`
/// needs only the C library (relocated by then) and atomics. `main` installs them again and
/// reports an error; this early call has nowhere to report one.
#[used]
#[unsafe(link_section = ".preinit_array")]
static INSTALL_SIGNAL_HANDLERS_BEFORE_CONSTRUCTORS: extern "C" fn() = install_before_constructors;

extern "C" fn install_before_constructors() {
    let _ = quadd_process::signals::install();
}

fn main() -> ExitCode {
    // First of all: a SIGINT/SIGTERM/SIGHUP during the start-up must reach the loop, which
    // then finishes the log (quadd_process::signals).
    let installed = quadd_process::signals::install();
    // clap exits with code 2 on a usage error.
    let cli = Cli::parse();
    let polls_signals = match &cli.command {
        None => !cli.mode.print_config,
        // convert and report poll it too: a stop leaves the earlier output, not a part.
        Some(c) => matches!(
            c,
            Command::Emulate(_) | Command::Convert { .. } | Command::Report { .. }
        ),
    };
    let armed = if polls_signals {
        installed
    } else {
        quadd_process::signals::release()
    };
    if let Err(e) = armed {
        quadd_files::output::warn(&format!(
            "quadd: error: setting the SIGINT/SIGTERM/SIGHUP handlers: {e}"
        ));
        return ExitCode::from(1);
    }
    match run(&cli) {
        Ok(Outcome::Success) => ExitCode::SUCCESS,
        Ok(Outcome::MissionFailed) => ExitCode::from(1),
        Err(e) => {
            let code = e.exit_code();
            quadd_files::output::warn(&format!("quadd: error: {e}"));
            ExitCode::from(code)
        }
    }
}
