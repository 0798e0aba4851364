//! `quadd` binary: parse the command line, run, map the result to the pinned exit codes
//! (0 success, 1 mission failed, 2 bad arguments or configuration).

use std::process::ExitCode;

use clap::Parser;
use quadd_daemon::cli::Cli;
use quadd_daemon::{Outcome, run};

fn main() -> ExitCode {
    // clap exits with code 2 on a usage error.
    let cli = Cli::parse();
    match run(&cli) {
        Ok(Outcome::Success) => ExitCode::SUCCESS,
        Ok(Outcome::MissionFailed) => ExitCode::from(1),
        Err(e) => {
            let code = e.exit_code();
            quadd_daemon::output::warn(&format!("quadd: error: {e}"));
            ExitCode::from(code)
        }
    }
}
