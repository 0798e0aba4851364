//! The command profiles of docs/hardware.md end to end: `[link] profile = "attitude"` flown by
//! `quadd --hardware PTY --camera URL` against `quadd emulate --pty --camera-port 0` being the
//! configured autopilot (PX4 in OFFBOARD, ArduPilot in GUIDED_NOGPS with its climb-rate thrust
//! field), the first SIGINT of a PX4 hover handing the vehicle to AUTO.LAND, the profile ×
//! autopilot combinations refused at load, the attitude profile in `--sim`, and `quadd check`
//! against the emulator (ready, no barometer, a camera that stops).
//!
//! The HIL flights each take their real flight time (~30 s) and run in parallel; their seeds
//! (41, 42, 43) are used by no other test. Their config also sets `failsafe.imu_timeout_s =
//! 0.5`: the emulator and quadd share two loaded cores (see `hardware.rs::spawn_hover`).

use std::collections::BTreeMap;
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use quadd_link::autopilot::{custom_mode, mode_name};
use quadd_link::{Autopilot, FlightMode};

use crate::emulate::{emulator_with_camera, sigterm, state_of, truth};
use crate::hardware::{sigint, wait_with_limit};
use crate::support::{
    Msg, TempDir, assert_summary_declared, expect_code, expect_refused, instance, json_of, quadd,
    read_mcap, run_in_within,
};
use quadd_daemon::summary::Runs;

/// Kills and reaps a child when the test ends, whatever happens.
struct Reap(Option<Child>);

impl Reap {
    fn get(&self) -> &Child {
        self.0.as_ref().unwrap()
    }

    fn take(&mut self) -> Child {
        self.0.take().unwrap()
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The integrator's attitude configuration for `autopilot` (docs/hardware.md §10), read by
/// both the emulator and quadd.
fn attitude_toml(autopilot: &str) -> String {
    format!(
        "[link]\nprofile = \"attitude\"\nautopilot = \"{autopilot}\"\n\
         # 200 Hz SET_ATTITUDE_TARGET does not fit 115200 (the pty ignores the baud rate)\n\
         baud = 921600\n\n[failsafe]\nimu_timeout_s = 0.5\n"
    )
}

fn text(out: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn read_json(path: &std::path::Path) -> serde_json::Value {
    let s =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&s).unwrap()
}

/// `autopilot.modes` of a hardware summary: (t [s], custom mode, name).
fn summary_modes(hw: &serde_json::Value) -> Vec<(f64, u64, String)> {
    hw["autopilot"]["modes"]
        .as_array()
        .unwrap_or_else(|| panic!("no autopilot.modes in {hw:#}"))
        .iter()
        .map(|m| {
            (
                m["t"].as_f64().unwrap(),
                m["custom_mode"].as_u64().unwrap(),
                m["mode"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

/// The mode the vehicle was in at `t` according to `modes` (the last change at or before it).
fn mode_at(modes: &[(f64, u64, String)], t: f64) -> Option<&str> {
    modes.iter().rfind(|m| m.0 <= t).map(|m| m.2.as_str())
}

/// The values (custom modes) of the log's `vehicle_mode` events, in order.
fn vehicle_mode_events(log: &BTreeMap<String, Vec<Msg>>) -> Vec<u64> {
    json_of(log, "/events")
        .iter()
        .filter(|e| e["kind"] == "vehicle_mode")
        .map(|e| e["value"].as_f64().unwrap() as u64)
        .collect()
}

/// The emulator's `mode_log` from its /state.json: (vehicle time [s], mode name).
fn emulator_mode_log(state: &serde_json::Value) -> Vec<(f64, String)> {
    state["mode_log"]
        .as_array()
        .unwrap_or_else(|| panic!("no mode_log in {state:#}"))
        .iter()
        .map(|e| (e[0].as_f64().unwrap(), e[1].as_str().unwrap().to_string()))
        .collect()
}

/// One HIL landing with the attitude profile on `autopilot`.
struct Landing {
    _dir: TempDir,
    hw_out: Output,
    hw: serde_json::Value,
    emu: serde_json::Value,
    /// The emulator's /state.json when quadd had exited.
    state: serde_json::Value,
    log: BTreeMap<String, Vec<Msg>>,
}

fn fly_attitude_landing(
    autopilot: &str,
    seed: u64,
    emulator_args: &[&str],
    extra_toml: &str,
) -> Landing {
    let tag = format!("prof-{autopilot}-{seed}");
    let dir = TempDir::new(&tag);
    let cfg = dir.path("attitude.toml");
    std::fs::write(&cfg, attitude_toml(autopilot) + extra_toml).unwrap();
    let cfg = cfg.to_str().unwrap().to_string();
    let emu_json = dir.path("emu.json");
    let seed_arg = seed.to_string();
    let mut args = vec![
        "--seed",
        &seed_arg,
        "--config",
        &cfg,
        "--summary",
        emu_json.to_str().unwrap(),
    ];
    args.extend_from_slice(emulator_args);
    let (emu, device, url) = emulator_with_camera(&args);
    let mut emu = Reap(Some(emu));
    let at_rest = truth(&url);
    assert_eq!(at_rest["autopilot"], autopilot, "{at_rest}");
    let hw = quadd()
        .current_dir(&dir.0)
        .args([
            "--hardware",
            &device,
            "--camera",
            &url,
            "--config",
            &cfg,
            "--log",
            "hw.mcap",
            "--summary",
            "hw.json",
            "--instance",
            &instance(&tag.replace('-', "_")),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // ~30 s of flight; the limit only catches a hang.
    let (hw_out, _) = wait_with_limit(hw, Duration::from_mins(4));
    let state = truth(&url);
    let emu = emu.take();
    sigterm(&emu);
    let emu_out = emu.wait_with_output().unwrap();
    assert_eq!(emu_out.status.code(), Some(0), "the emulator's exit");
    let hw = read_json(&dir.path("hw.json"));
    let emu = read_json(&emu_json);
    let log = read_mcap(&dir.path("hw.mcap"));
    Landing {
        _dir: dir,
        hw_out,
        hw,
        emu,
        state,
        log,
    }
}

/// The facts every attitude landing must show, on `ap` whose profile mode is `mode`.
fn expect_attitude_landing(l: &Landing, ap: Autopilot, mode: &str, seed: u64) {
    let t = text(&l.hw_out);
    let (hw, emu) = (&l.hw, &l.emu);
    // quadd landed it and says so (exit 0) ...
    assert_eq!(l.hw_out.status.code(), Some(0), "{t}\n{hw:#}");
    assert_eq!(hw["landed"], true, "{hw:#}");
    assert_eq!(hw["mission_met"], true, "{hw:#}");
    assert_eq!(hw["touchdown_source"], "estimate", "{hw:#}");
    // ... and the emulator's TRUE touchdown agrees: on the pad within 5 cm, gently.
    assert_eq!(emu["landed"], true, "{emu:#}");
    let (x, y) = (
        emu["touchdown"]["x"].as_f64().unwrap(),
        emu["touchdown"]["y"].as_f64().unwrap(),
    );
    let speed = emu["touchdown"]["speed"].as_f64().unwrap();
    println!(
        "HIL attitude × {} landing, seed {seed}: true touchdown {:.2} cm from the pad at {speed:.3} \
         m/s",
        ap.as_str(),
        100.0 * x.hypot(y)
    );
    assert!(
        x.hypot(y) < 0.05,
        "true touchdown ({x}, {y}) m from the pad"
    );
    assert!(speed < 0.5, "true touchdown speed {speed} m/s");
    // The profile and autopilot as configured; quadd itself landed it (no hand-over, no
    // take-over by the autopilot, no failsafe).
    let a = &hw["autopilot"];
    assert_eq!(a["name"], ap.as_str(), "{a:#}");
    assert_eq!(a["profile"], "attitude", "{a:#}");
    assert!(a["handed_over_t"].is_null(), "{a:#}");
    assert_eq!(a["landed_by_autopilot"], false, "{a:#}");
    assert!(a["took_over"].is_null() && a["failsafe"].is_null(), "{a:#}");
    // The profile's mode was entered before the flight (t = 0 is the first tick after ARM)
    // and was the vehicle's mode when the flight started.
    let modes = summary_modes(hw);
    let want = custom_mode(ap, FlightMode::Offboard).unwrap();
    assert_eq!(mode_name(ap, want), mode);
    let entered = modes
        .iter()
        .find(|m| m.2 == mode)
        .unwrap_or_else(|| panic!("{mode} not in autopilot.modes {modes:?}"));
    assert!(entered.0 < 0.0, "{mode} entered at t = {} s", entered.0);
    assert_eq!(u64::from(want), entered.1, "{modes:?}");
    assert_eq!(mode_at(&modes, 0.0), Some(mode), "{modes:?}");
    // The log has every mode change as a `vehicle_mode` event, the same ones in the same order.
    let events = vehicle_mode_events(&l.log);
    assert!(events.contains(&u64::from(want)), "{events:?}");
    assert_eq!(
        events,
        modes.iter().map(|m| m.1).collect::<Vec<_>>(),
        "vehicle_mode events vs autopilot.modes"
    );
    // The emulated autopilot's own mode log shows the profile's mode, and it took no failsafe.
    assert!(l.state["setpoints_received"].as_u64().unwrap() > 1000);
    let log = emulator_mode_log(&l.state);
    assert!(log.iter().any(|m| m.1 == mode), "{log:?}");
    assert!(l.state["failsafe"].is_null(), "{}", l.state);
    // Last, so that the facts above are checked whatever these find: the autopilot ignored
    // none of quadd's setpoints (each one sent was one it flies in its mode) ...
    if let Some(n) = emu.get("unsupported_setpoints") {
        assert_eq!(n, 0, "{emu:#}");
    }
    assert_eq!(
        l.state["unsupported_setpoints"],
        0,
        "setpoints the emulated {} ignored (sent outside {mode}); its mode log {log:?}",
        ap.as_str()
    );
    // ... and both summaries have exactly the declared keys.
    assert_declared(&[(emu, Runs::EMULATE), (hw, Runs::HARDWARE)]);
}

/// [`assert_summary_declared`] for several summaries at once, naming every disagreement.
fn assert_declared(summaries: &[(&serde_json::Value, Runs)]) {
    let bad: Vec<String> = summaries
        .iter()
        .filter_map(|(s, runs)| {
            let (undeclared, missing) = quadd_daemon::summary::check(s, *runs);
            (!(undeclared.is_empty() && missing.is_empty())).then(|| {
                format!(
                    "{}: undeclared {undeclared:?}, missing {missing:?}",
                    runs.names()
                )
            })
        })
        .collect();
    assert!(
        bad.is_empty(),
        "the summaries and quadd_daemon::summary::FIELDS disagree:\n{}",
        bad.join("\n")
    );
}

#[test]
fn hil_profiles_attitude_on_px4_lands_on_the_pad_in_offboard() {
    // GIVEN the emulator as a PX4 vehicle at seed 41's offset from the pad, and quadd
    // configured for the attitude profile on PX4,
    // WHEN quadd flies its landing with SET_ATTITUDE_TARGET through PX4's attitude loop,
    let l = fly_attitude_landing("px4", 41, &[], "");
    // THEN the thrust field is PX4's collective thrust, OFFBOARD was entered before the
    // flight, and the true touchdown is on the pad.
    let tf = l.hw["autopilot"]["thrust_field"]
        .as_str()
        .unwrap_or_default();
    assert!(tf.starts_with("collective thrust"), "{tf}");
    expect_attitude_landing(&l, Autopilot::Px4, "OFFBOARD", 41);
}

#[test]
fn hil_profiles_attitude_on_ardupilot_lands_with_the_climb_rate_thrust_field_in_guided_nogps() {
    // GIVEN the emulator as an ArduCopter (GUID_OPTIONS 0: the thrust field is a climb rate)
    // at seed 42's offset, and quadd configured for the attitude profile on ArduPilot,
    let l = fly_attitude_landing("ardupilot", 42, &[], "");
    // THEN quadd read the climb-rate meaning from the vehicle (never a thrust into it: it
    // landed), entered GUIDED_NOGPS before the flight, and the true touchdown is on the pad.
    let tf = l.hw["autopilot"]["thrust_field"]
        .as_str()
        .unwrap_or_default();
    assert!(
        tf.starts_with("climb rate") && tf.contains("2.50 m/s") && tf.contains("1.50 m/s"),
        "WPNAV_SPEED_UP/DN 250/150 cm/s read: {tf}"
    );
    expect_attitude_landing(&l, Autopilot::ArduPilot, "GUIDED_NOGPS", 42);
}

#[test]
fn hil_profiles_attitude_on_ardupilot_with_guid_options_bit_3_flies_the_field_as_thrust() {
    // GIVEN an ArduCopter whose GUID_OPTIONS has bit 3 (8: "SetAttitudeTarget_ThrustAsThrust")
    // set, at seed 45's offset — a 1.0 kg vehicle, so its hover thrust is 0.625 of full, not
    // the climb-rate meaning's 0.5 "hold" (which Table 1's 0.5 hover would hide),
    let l = fly_attitude_landing(
        "ardupilot",
        45,
        &["--guid-options", "8"],
        "\n[vehicle]\nm = 1.0\n",
    );
    // THEN quadd read that meaning from the vehicle and sent collective thrust (climb-rate
    // fields would hold 0.5, 80 % of the hover thrust: the vehicle would not climb), and it
    // landed.
    let tf = l.hw["autopilot"]["thrust_field"]
        .as_str()
        .unwrap_or_default();
    assert!(tf.starts_with("collective thrust (hover at 0.625)"), "{tf}");
    expect_attitude_landing(&l, Autopilot::ArduPilot, "GUIDED_NOGPS", 45);
}

#[test]
fn hil_profiles_attitude_px4_hover_first_sigint_hands_the_vehicle_to_auto_land() {
    // GIVEN the emulator as a PX4 vehicle and quadd flying `--scenario hover` in the attitude
    // profile with the emulator's camera
    let dir = TempDir::new("prof-handover");
    let cfg = dir.path("attitude.toml");
    std::fs::write(&cfg, attitude_toml("px4")).unwrap();
    let cfg = cfg.to_str().unwrap().to_string();
    let emu_json = dir.path("emu.json");
    let (emu, device, url) = emulator_with_camera(&[
        "--seed",
        "43",
        "--config",
        &cfg,
        "--summary",
        emu_json.to_str().unwrap(),
    ]);
    let mut emu = Reap(Some(emu));
    let mut hw = Reap(Some(
        quadd()
            .current_dir(&dir.0)
            .args([
                "--hardware",
                &device,
                "--camera",
                &url,
                "--config",
                &cfg,
                "--scenario",
                "hover",
                "--log",
                "hw.mcap",
                "--summary",
                "hw.json",
                "--instance",
                &instance("prof_handover"),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    // WHEN the vehicle is up in OFFBOARD, centred over the pad (its hover is held over the
    // marker: without one the mission never reaches its hover phase) at the hover height
    // (truth above 1.3 m of its 1.5 m; it rests at 0.15 m), and 15 s more (the mission's
    // slide to the centre and into its hover phase takes ~7 s in the landing),
    let h = |s: &serde_json::Value| -state_of(s)[2];
    let off = |s: &serde_json::Value| state_of(s)[0].hypot(state_of(s)[1]);
    let t0 = Instant::now();
    loop {
        let s = truth(&url);
        if h(&s) > 1.3 && off(&s) < 0.1 && s["mode_name"] == "OFFBOARD" {
            break;
        }
        if let Some(st) = hw.0.as_mut().unwrap().try_wait().unwrap() {
            let out = hw.take().wait_with_output().unwrap();
            panic!("quadd exited ({st}) before the hover\n{}", text(&out));
        }
        assert!(
            t0.elapsed() < Duration::from_mins(2),
            "not up within 120 s: {s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(15));
    let up = truth(&url);
    assert!(h(&up) > 1.2 && off(&up) < 0.2, "{up}");
    assert_eq!(up["mode_name"], "OFFBOARD", "{up}");
    // ... ONE SIGINT
    sigint(hw.get());
    // THEN the emulator's truth comes down and disarms in the autopilot's own landing
    // (0.7 m/s, land detector 1 s, auto-disarm 2 s later: ~5 s; 60 s is the loaded limit),
    let t1 = Instant::now();
    let down = loop {
        let s = truth(&url);
        if s["armed"] == false {
            break s;
        }
        assert!(
            t1.elapsed() < Duration::from_mins(1),
            "still armed 60 s after the SIGINT: {s}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    // ... and quadd, watching, exits 0 once the vehicle disarmed.
    let (out, _) = wait_with_limit(hw.take(), Duration::from_mins(1));
    let t = text(&out);
    let state = truth(&url);
    let emu = emu.take();
    sigterm(&emu);
    assert_eq!(emu.wait_with_output().unwrap().status.code(), Some(0));
    assert_eq!(out.status.code(), Some(0), "{t}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("the autopilot landed the vehicle"),
        "{t}"
    );
    assert!(h(&down) < 0.3 && state["on_ground"] == true, "{state}");
    // The emulator landed in AUTO.LAND because quadd asked for it, not by its offboard-loss
    // failsafe (COM_OF_LOSS_T, which would also end in AUTO.LAND): no failsafe taken, and its
    // mode log has AUTO.LAND after OFFBOARD.
    assert!(state["failsafe"].is_null(), "{state}");
    let log = emulator_mode_log(&state);
    let offboard = log
        .iter()
        .position(|m| m.1 == "OFFBOARD")
        .unwrap_or_else(|| panic!("{log:?}"));
    let land = log
        .iter()
        .position(|m| m.1.starts_with("AUTO.LAND"))
        .unwrap_or_else(|| panic!("no AUTO.LAND in {log:?}"));
    assert!(offboard < land && log[offboard].0 <= log[land].0, "{log:?}");
    // The summary: handed over at the signal, landed by the autopilot, the mission met.
    let hw = read_json(&dir.path("hw.json"));
    let a = &hw["autopilot"];
    let handed = a["handed_over_t"]
        .as_f64()
        .unwrap_or_else(|| panic!("handed_over_t not set: {a:#}"));
    assert!(handed > 0.0, "{a:#}");
    assert_eq!(a["landed_by_autopilot"], true, "{a:#}");
    assert!(a["took_over"].is_null(), "{a:#}");
    assert_eq!(hw["land_requested"], true, "{hw:#}");
    assert_eq!(hw["mission_met"], true, "{hw:#}");
    // ... and its mode list: OFFBOARD before the flight, AUTO.LAND after the hand-over (the
    // HEARTBEAT shows it up to 1 s later; 0.5 s allows for the tick clock against the link's).
    let modes = summary_modes(&hw);
    assert_eq!(mode_at(&modes, 0.0), Some("OFFBOARD"), "{modes:?}");
    let auto_land = modes
        .iter()
        .find(|m| m.2 == "AUTO.LAND")
        .unwrap_or_else(|| panic!("no AUTO.LAND in {modes:?}"));
    assert!(auto_land.0 > handed - 0.5, "{modes:?} handed over {handed}");
    let land_cm = custom_mode(Autopilot::Px4, FlightMode::Land).unwrap();
    assert_eq!(auto_land.1, u64::from(land_cm));
    let events = vehicle_mode_events(&read_mcap(&dir.path("hw.mcap")));
    assert!(events.contains(&u64::from(land_cm)), "{events:?}");
    assert_declared(&[(&hw, Runs::HARDWARE)]);
}

// ---------------------------------------------------------------------------------------
// Configuration facts (no HIL)

#[test]
fn profiles_an_autopilot_that_cannot_fly_the_profile_is_refused_at_load_naming_link_profile() {
    let dir = TempDir::new("prof-refused");
    for (name, toml, needles) in [
        (
            "torque-px4.toml",
            "[link]\nprofile = \"torque\"\nautopilot = \"px4\"\n",
            &["link.profile", "PX4", "SET_ACTUATOR_CONTROL_TARGET"][..],
        ),
        (
            "torque-ardupilot.toml",
            "[link]\nprofile = \"torque\"\nautopilot = \"ardupilot\"\n",
            &["link.profile", "ArduPilot"],
        ),
        (
            "lt-generic.toml",
            "[link]\nprofile = \"landing-target\"\nautopilot = \"generic\"\n",
            &["link.profile", "landing-target"],
        ),
        (
            "hover-thrust.toml",
            "[link]\nprofile = \"attitude\"\nhover_thrust = 1.5\n",
            &["link.hover_thrust", "1.5"],
        ),
    ] {
        std::fs::write(dir.path(name), toml).unwrap();
        // Every front end that loads the file refuses it at once (exit 2, naming the key):
        // the simulation, the emulator and the pre-flight check.
        for args in [
            vec!["--sim", "--duration", "0.1", "--config", name],
            vec!["emulate", "--pty", "--config", name],
            vec!["check", "--hardware", "/dev/null", "--config", name],
        ] {
            let out = run_in_within(&dir.0, &args, 20);
            let mut with_file = needles.to_vec();
            with_file.push(name);
            expect_refused(&out, &with_file);
        }
    }
}

#[test]
fn profiles_the_attitude_profile_changes_the_simulated_landing() {
    // GIVEN the default landing (seed 3) with the default torque profile, and with
    // `[link] profile = "attitude"` on PX4 (the stack's attitude target flown through the
    // simulated PX4 attitude loop),
    let dir = TempDir::new("prof-sim");
    std::fs::write(
        dir.path("att.toml"),
        "[link]\nprofile = \"attitude\"\nautopilot = \"px4\"\n",
    )
    .unwrap();
    let fly = |tag: &str, extra: &[&str]| {
        let (summary, log, inst) = (format!("{tag}.json"), format!("{tag}.mcap"), instance(tag));
        let mut args = vec![
            "--sim",
            "--seed",
            "3",
            "--summary",
            &summary,
            "--log",
            &log,
            "--instance",
            &inst,
        ];
        args.extend_from_slice(extra);
        let out = run_in_within(&dir.0, &args, 300);
        expect_code(&out, 0);
        read_json(&dir.path(&summary))
    };
    let (torque, attitude) = std::thread::scope(|s| {
        let a = s.spawn(|| fly("torque", &[]));
        let b = s.spawn(|| fly("attitude", &["--config", "att.toml"]));
        (a.join().unwrap(), b.join().unwrap())
    });
    // THEN both land on the pad on the truth ...
    for s in [&torque, &attitude] {
        assert_eq!(s["scenario"], "landing");
        assert_eq!(s["landed"], true, "{s:#}");
        assert_eq!(s["touchdown_source"], "truth", "{s:#}");
        assert!(s["touchdown"]["error_m"].as_f64().unwrap() < 0.05, "{s:#}");
        assert_summary_declared(s, Runs::VISION);
    }
    // ... and the key changed the flight: another touchdown and final state.
    assert_ne!(torque["touchdown"], attitude["touchdown"]);
    assert_ne!(torque["final_state"], attitude["final_state"]);
}

// ---------------------------------------------------------------------------------------
// `quadd check` against the emulator

/// `quadd check --hardware DEVICE` with `extra`, within 60 s (the check itself takes ~5 s).
fn check_run(dir: &TempDir, device: &str, extra: &[&str]) -> Output {
    let mut args = vec!["check", "--hardware", device];
    args.extend_from_slice(extra);
    run_in_within(&dir.0, &args, 60)
}

/// The table row whose check column starts with `check`.
fn row<'a>(out: &'a str, check: &str) -> &'a str {
    out.lines()
        .find(|l| l.starts_with(check))
        .unwrap_or_else(|| panic!("no row {check:?} in\n{out}"))
}

/// The number before `unit` in `row` (`HIGHRES_IMU at 49.7 Hz` → 49.7).
fn rate_in(row: &str, unit: &str) -> f64 {
    let i = row
        .find(unit)
        .unwrap_or_else(|| panic!("no {unit:?} in {row:?}"));
    let num: String = row[..i]
        .trim_end()
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    num.parse()
        .unwrap_or_else(|_| panic!("no number before {unit:?} in {row:?}"))
}

#[test]
fn check_profiles_the_emulated_vehicles_are_ready_with_their_imu_and_barometer_rates() {
    let dir = TempDir::new("check-ready");
    std::fs::write(dir.path("px4.toml"), attitude_toml("px4")).unwrap();
    std::fs::write(dir.path("ardupilot.toml"), attitude_toml("ardupilot")).unwrap();
    for (cfg, autopilot) in [
        (None, "generic"),
        (Some("px4.toml"), "px4"),
        (Some("ardupilot.toml"), "ardupilot"),
    ] {
        // GIVEN the emulator as that autopilot, at rest, its camera served
        let mut args = vec!["--seed", "44"];
        let cfg_path = cfg.map(|c| dir.path(c).display().to_string());
        if let Some(c) = &cfg_path {
            args.extend(["--config", c.as_str()]);
        }
        let (emu, device, url) = emulator_with_camera(&args);
        let emu = Reap(Some(emu));
        // WHEN `quadd check` looks at it (never arming) with the same configuration
        let mut extra = vec!["--camera", url.as_str()];
        if let Some(c) = &cfg_path {
            extra.extend(["--config", c.as_str()]);
        }
        let out = check_run(&dir, &device, &extra);
        let state = truth(&url);
        drop(emu);
        // THEN it is ready (exit 0), with the IMU at the requested 50 Hz and the barometer
        // at 10 Hz (±20 %: a loaded machine's window), the camera at its 30 frames/s,
        let t = text(&out);
        assert_eq!(out.status.code(), Some(0), "{autopilot}: {t}");
        let table = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(table.contains("quadd check: ready"), "{t}");
        let imu = row(&table, "IMU telemetry");
        assert!(
            imu.contains("HIGHRES_IMU (id 0) at") && imu.ends_with("ok"),
            "{imu}"
        );
        let imu_hz = rate_in(imu, "Hz");
        assert!((40.0..=60.0).contains(&imu_hz), "{autopilot}: {imu}");
        let baro = row(&table, "barometer telemetry");
        assert!(
            baro.contains("SCALED_PRESSURE") && baro.ends_with("ok"),
            "{baro}"
        );
        let baro_hz = rate_in(baro, "Hz");
        assert!((8.0..=12.0).contains(&baro_hz), "{autopilot}: {baro}");
        let cam = rate_in(row(&table, "camera frame rate"), "frames/s");
        assert!((20.0..=36.0).contains(&cam), "{autopilot}: {table}");
        // ... the autopilot named as configured, disarmed, and on ArduPilot the thrust field's
        // meaning read from the vehicle; the vehicle was never armed.
        // (a generic vehicle's HEARTBEAT names some autopilot — the emulator's says
        // ArduPilotMega — and generic accepts any)
        let ap = row(&table, "autopilot");
        assert!(
            ap.contains(&format!("link.autopilot = {autopilot}")) && ap.ends_with("ok"),
            "{ap}"
        );
        if autopilot != "generic" {
            assert_eq!(ap.split_whitespace().nth(1), Some(autopilot), "{ap}");
        }
        assert!(row(&table, "vehicle state").contains("disarmed"), "{table}");
        if autopilot == "ardupilot" {
            let tf = row(&table, "thrust field");
            assert!(tf.contains("climb rate") && tf.ends_with("ok"), "{tf}");
        }
        assert_eq!(state["armed"], false, "{state}");
        println!("quadd check on {autopilot}:\n{table}");
    }
}

#[test]
fn check_profiles_a_vehicle_without_a_barometer_is_not_ready() {
    // GIVEN an emulated vehicle without a barometer
    let dir = TempDir::new("check-nobaro");
    let (emu, device, _url) = emulator_with_camera(&["--no-barometer"]);
    let emu = Reap(Some(emu));
    // WHEN `quadd check` looks at it
    let out = check_run(&dir, &device, &[]);
    drop(emu);
    // THEN it is not ready (exit 1), the barometer row failing with "no barometer", the IMU
    // still fine
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    let table = String::from_utf8_lossy(&out.stdout).into_owned();
    let baro = row(&table, "barometer telemetry");
    assert!(
        baro.contains("no barometer") && baro.ends_with("FAIL"),
        "{baro}"
    );
    assert!(row(&table, "IMU telemetry").ends_with("ok"), "{table}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not ready: barometer telemetry: no barometer"),
        "{t}"
    );
    assert!(!table.contains("quadd check: ready"), "{t}");
}

/// Writes an MJPG/AVI of `frames` plain 640×480 frames at `fps` (the default camera's size).
fn write_short_clip(path: &std::path::Path, frames: usize, fps: f64) {
    use opencv::core::{Mat, Scalar, Size};
    use opencv::prelude::*;
    use opencv::videoio;
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = videoio::VideoWriter::new(
        path.display().to_string(),
        fourcc,
        fps,
        Size::new(640, 480),
        true,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "OpenCV cannot write MJPG/AVI here");
    for i in 0..frames {
        let grey = 60.0 + 5.0 * i as f64;
        let img =
            Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC3, Scalar::all(grey))
                .unwrap();
        w.write(&img).unwrap();
    }
    w.release().unwrap();
}

#[test]
fn check_profiles_a_camera_that_stops_during_the_window_is_not_ready_naming_the_camera_rate() {
    // GIVEN a camera that delivers 30 frames/s for 2 s and then ends (a 60-frame clip, played
    // in real time from the start of the check), so that it stops inside the 3 s window
    // (which opens after the heartbeat and the rate requests, ~0.5–1.5 s in),
    let dir = TempDir::new("check-camstop");
    let clip = dir.path("short.avi");
    write_short_clip(&clip, 60, 30.0);
    let (emu, device, _url) = emulator_with_camera(&[]);
    let emu = Reap(Some(emu));
    // WHEN `quadd check` looks at the vehicle and that camera
    let out = check_run(&dir, &device, &["--camera", clip.to_str().unwrap()]);
    drop(emu);
    // THEN it is not ready (exit 1): the camera frame rate row fails (a camera that stopped
    // delivers nothing, whatever its average over the window), and the stop is named.
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    let table = String::from_utf8_lossy(&out.stdout).into_owned();
    let rate = row(&table, "camera frame rate");
    assert!(rate.ends_with("FAIL"), "{table}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not ready: camera frame rate"), "{t}");
    assert!(table.contains("end of the video file"), "{table}");
    // The vehicle's own rows are fine: only the camera is at fault.
    assert!(row(&table, "IMU telemetry").ends_with("ok"), "{table}");
    assert!(
        row(&table, "barometer telemetry").ends_with("ok"),
        "{table}"
    );
}
