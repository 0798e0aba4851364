//! Property tests (issue 13): the configuration loader and the replay reader take arbitrary
//! bytes without panicking and without unbounded memory (their inputs are bounded before they
//! are read: 1 MiB of TOML, 4 GiB of log); a real log with bytes flipped, cut or spliced is
//! replayed or refused, never a panic.

#![allow(clippy::unwrap_used, reason = "tests")]

use std::path::PathBuf;
use std::sync::OnceLock;

use proptest::prelude::*;
use quadd_config::Config;

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("quadd-props-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A real log of a short paper run, made once by the binary under test.
fn real_log() -> &'static [u8] {
    static LOG: OnceLock<Vec<u8>> = OnceLock::new();
    LOG.get_or_init(|| {
        let p = scratch().join("real.mcap");
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_quadd"))
            .args([
                "--sim",
                "--scenario",
                "example3",
                "--duration",
                "0.3",
                "--log",
            ])
            .arg(&p)
            .args(["--instance", &format!("props_{}", std::process::id())])
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::read(&p).unwrap()
    })
}

/// Text that looks like TOML often enough to reach the deeper paths of the parser and the
/// validation: sections, keys of the real configuration, and wild values.
fn tomlish() -> impl Strategy<Value = String> {
    let line = prop_oneof![
        Just("[sim]".to_string()),
        Just("[loop]".to_string()),
        Just("[controller]".to_string()),
        Just("[vehicle]".to_string()),
        (
            prop::sample::select(vec![
                "rate_hz",
                "h_max_s",
                "rtol",
                "duration_s",
                "seed",
                "m",
                "physics_step_s",
                "scenario",
                "q_diag",
                "x[0]",
                "",
            ]),
            prop::sample::select(vec![
                "1",
                "-1",
                "1e308",
                "nan",
                "inf",
                "0",
                "\"x\"",
                "[1, 2]",
                "{a = 1}",
                "1e-13",
                "18446744073709551616",
                "true",
                "\"\"\"",
                "[[",
                "'",
                "=",
            ]),
        )
            .prop_map(|(k, v)| format!("{k} = {v}")),
        "\\PC{0,40}",
    ];
    prop::collection::vec(line, 0..30).prop_map(|l| l.join("\n"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn the_config_loader_takes_arbitrary_text(text in tomlish()) {
        match Config::from_toml_str(&text, "p.toml") {
            // Whatever loads is valid.
            Ok(mut c) => prop_assert!(c.check("p.toml").is_ok()),
            Err(e) => prop_assert!(e.to_string().starts_with("p.toml"), "{e}"),
        }
    }

    #[test]
    fn the_config_loader_takes_arbitrary_bytes_from_a_file(
        bytes in prop::collection::vec(any::<u8>(), 0..4096),
    ) {
        let p = scratch().join(format!("b{}.toml", bytes.len()));
        std::fs::write(&p, &bytes).unwrap();
        if let Err(e) = Config::load(&p) {
            prop_assert!(e.to_string().starts_with(&p.display().to_string()), "{e}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn the_replay_reader_takes_arbitrary_bytes(
        bytes in prop::collection::vec(any::<u8>(), 0..4096),
        with_magic in any::<bool>(),
    ) {
        let mut data = if with_magic { b"\x89MCAP0\r\n".to_vec() } else { Vec::new() };
        data.extend_from_slice(&bytes);
        let p = scratch().join(format!("r{}-{with_magic}.mcap", bytes.len()));
        std::fs::write(&p, &data).unwrap();
        // Err (not a log) or a report: never a panic.
        let _ = quadd_logtools::replay::replay(&p);
    }

    #[test]
    fn a_damaged_real_log_is_replayed_or_refused_never_a_panic(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
        cut in any::<prop::sample::Index>(),
        do_cut in any::<bool>(),
    ) {
        let mut data = real_log().to_vec();
        for (i, b) in &flips {
            let i = i.index(data.len());
            data[i] ^= b | 1;
        }
        if do_cut {
            data.truncate(cut.index(data.len()));
        }
        let p = scratch().join(format!("d{}.mcap", data.len()));
        std::fs::write(&p, &data).unwrap();
        if let Ok(r) = quadd_logtools::replay::replay(&p) {
            // A replay that says it compared ticks read them from the log.
            prop_assert!(r.compared <= 60 + 1, "{} ticks from a 0.3 s log", r.compared);
        }
    }
}
