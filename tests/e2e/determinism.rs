//! Same configuration and seed → identical messages; another seed changes the noisy sensors.

use crate::support::{TempDir, expect_code, instance, read_mcap, run_in};

fn payloads(
    dir: &TempDir,
    name: &str,
    seed: &str,
) -> std::collections::BTreeMap<String, Vec<crate::support::Msg>> {
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example2",
            "--duration",
            "8",
            "--seed",
            seed,
            "--log",
            name,
            "--instance",
            &instance("det"),
        ],
    );
    expect_code(&out, 0);
    read_mcap(&dir.path(name))
}

#[test]
fn two_runs_with_the_same_seed_give_byte_identical_commands_and_estimates() {
    let dir = TempDir::new("det");
    let a = payloads(&dir, "a.mcap", "5");
    let b = payloads(&dir, "b.mcap", "5");
    for topic in [
        "/control/command",
        "/estimate/state",
        "/truth/state",
        "/imu",
        "/vision/marker",
    ] {
        let (x, y) = (&a[topic], &b[topic]);
        assert_eq!(x.len(), y.len(), "{topic}");
        assert_eq!(x.len() > 1000, topic != "/vision/marker", "{topic}");
        for (m, n) in x.iter().zip(y) {
            assert_eq!(m.log_time, n.log_time, "{topic}");
            assert_eq!(m.data, n.data, "{topic} differs at {}", m.log_time);
        }
    }
    // A different seed changes the noisy IMU, not the state-feedback control of the paper
    // profile (the controller never sees the IMU there).
    let c = payloads(&dir, "c.mcap", "6");
    let same_imu = a["/imu"]
        .iter()
        .zip(&c["/imu"])
        .filter(|(m, n)| m.data == n.data)
        .count();
    assert_eq!(same_imu, 0);
    assert!(
        a["/control/command"]
            .iter()
            .zip(&c["/control/command"])
            .all(|(m, n)| m.data == n.data)
    );
}

#[test]
fn a_realtime_run_logs_the_same_messages_as_a_lockstep_run() {
    // The physics and the controller only see simulated time, so pacing changes nothing but
    // /loop/timing.
    let dir = TempDir::new("rtdet");
    for (name, extra) in [("lock.mcap", None), ("rt.mcap", Some("--realtime"))] {
        let mut args = vec![
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "1",
            "--log",
            name,
        ];
        args.extend(extra);
        let inst = instance("rtdet");
        args.extend(["--instance", inst.as_str()]);
        expect_code(&run_in(&dir.0, &args), 0);
    }
    let (a, b) = (
        read_mcap(&dir.path("lock.mcap")),
        read_mcap(&dir.path("rt.mcap")),
    );
    for topic in ["/control/command", "/estimate/state", "/imu"] {
        assert_eq!(a[topic].len(), 200, "{topic}");
        assert!(
            a[topic]
                .iter()
                .zip(&b[topic])
                .all(|(m, n)| m.data == n.data),
            "{topic}"
        );
    }
}

#[test]
fn the_noisy_landing_is_deterministic_per_seed_and_differs_between_seeds() {
    let dir = TempDir::new("landdet");
    let run = |name: &str, seed: &str| {
        let out = run_in(
            &dir.0,
            &[
                "--sim",
                "--scenario",
                "landing",
                "--duration",
                "6",
                "--seed",
                seed,
                "--log",
                name,
                "--instance",
                &instance("landdet"),
            ],
        );
        // Six seconds do not land: exit 1 (mission not met) with a complete log.
        expect_code(&out, 1);
        read_mcap(&dir.path(name))
    };
    let (a, b, c) = (run("a.mcap", "4"), run("b.mcap", "4"), run("c.mcap", "5"));
    for topic in [
        "/control/command",
        "/estimate/state",
        "/vision/marker",
        "/imu",
    ] {
        assert_eq!(a[topic].len(), b[topic].len(), "{topic}");
        assert!(
            a[topic]
                .iter()
                .zip(&b[topic])
                .all(|(m, n)| m.data == n.data),
            "{topic}"
        );
    }
    let same = a["/control/command"]
        .iter()
        .zip(&c["/control/command"])
        .filter(|(m, n)| m.data == n.data)
        .count();
    assert!(same < a["/control/command"].len() / 2, "{same}");
}
