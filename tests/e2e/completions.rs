//! `quadd completions bash|zsh|fish` and `quadd man`, checked against the real shells' parser
//! and against `quadd --help`.

use std::io::Write as _;
use std::process::{Command, Stdio};

use crate::support::{expect_code, quadd};

fn stdout_of(args: &[&str]) -> String {
    let out = quadd().args(args).output().unwrap();
    expect_code(&out, 0);
    String::from_utf8(out.stdout).unwrap()
}

/// The long flags `quadd --help` lists (`--sim`, `--print-config`, ...).
fn long_flags_of_help() -> Vec<String> {
    let help = stdout_of(&["--help"]);
    let mut flags: Vec<String> = Vec::new();
    for line in help.lines() {
        let line = line.trim_start();
        // Option lines start with the flag: "--log <FILE.mcap>", "-h, --help".
        let line = line
            .strip_prefix("-h, ")
            .or_else(|| line.strip_prefix("-V, "))
            .unwrap_or(line);
        if let Some(rest) = line.strip_prefix("--") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            if !name.is_empty() && !flags.contains(&name) {
                flags.push(name);
            }
        }
    }
    flags
}

/// The subcommands `quadd --help` lists.
fn subcommands_of_help() -> Vec<String> {
    let help = stdout_of(&["--help"]);
    help.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect()
}

#[test]
fn bash_accepts_the_bash_completion_and_it_completes_subcommands_and_flags() {
    let script = stdout_of(&["completions", "bash"]);
    // GIVEN the script, WHEN bash parses it without running it (-n), THEN it is valid.
    let mut child = Command::new("bash")
        .arg("-n")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(script.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "bash -n: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // AND, sourced into bash, completing `quadd re` offers `replay`, `quadd --sim --sc`
    // offers `--scenario` and `quadd --sim --scenario ` offers the scenario names.
    let dir = crate::support::TempDir::new("compl");
    let path = dir.path("quadd.bash");
    std::fs::write(&path, &script).unwrap();
    let complete = |words: &[&str]| -> Vec<String> {
        let words_array = words
            .iter()
            .map(|w| format!("'{w}'"))
            .collect::<Vec<_>>()
            .join(" ");
        let cword = words.len() - 1;
        let program = format!(
            "source '{}'\nCOMP_WORDS=({words_array})\nCOMP_CWORD={cword}\n\
             COMP_LINE=\"${{COMP_WORDS[*]}}\"\nCOMP_POINT=${{#COMP_LINE}}\n\
             _quadd quadd \"${{COMP_WORDS[$COMP_CWORD]}}\" \"${{COMP_WORDS[$COMP_CWORD-1]}}\"\n\
             printf '%s\\n' \"${{COMPREPLY[@]}}\"\n",
            path.display()
        );
        let out = Command::new("bash")
            .args(["--norc", "-c", &program])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect()
    };
    assert!(complete(&["quadd", "re"]).contains(&"replay".to_string()));
    assert!(complete(&["quadd", "--sim", "--sc"]).contains(&"--scenario".to_string()));
    let scenarios = complete(&["quadd", "--sim", "--scenario", ""]);
    for s in ["example1", "example2", "example3", "hover", "landing"] {
        assert!(scenarios.contains(&s.to_string()), "{scenarios:?}");
    }
}

#[test]
fn zsh_and_fish_completions_mention_every_subcommand_and_flag() {
    let subs = subcommands_of_help();
    assert!(subs.len() >= 5, "{subs:?}");
    let flags = long_flags_of_help();
    for shell in ["zsh", "fish"] {
        let script = stdout_of(&["completions", shell]);
        for s in &subs {
            assert!(script.contains(s.as_str()), "{shell}: no subcommand {s}");
        }
        for f in &flags {
            // zsh writes `--flag`; fish writes `-l flag`.
            let mentioned =
                script.contains(&format!("--{f}")) || script.contains(&format!("-l {f}"));
            assert!(mentioned, "{shell}: no flag --{f}");
        }
    }
}

#[test]
fn the_man_page_names_every_long_flag_of_help() {
    let roff = stdout_of(&["man"]);
    assert!(
        roff.contains(".TH quadd 1"),
        "{}",
        &roff[..200.min(roff.len())]
    );
    // roff writes a hyphen as `\-`.
    let text = roff.replace("\\-", "-");
    let flags = long_flags_of_help();
    assert!(flags.len() >= 15, "{flags:?}");
    for f in &flags {
        assert!(text.contains(&format!("--{f}")), "man page lacks --{f}");
    }
    for s in subcommands_of_help() {
        assert!(text.contains(&s), "man page lacks subcommand {s}");
    }
}

#[test]
fn an_unknown_shell_is_a_usage_error() {
    let out = quadd().args(["completions", "tcsh"]).output().unwrap();
    expect_code(&out, 2);
}
