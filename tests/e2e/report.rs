//! `quadd report` in a real browser: the page of a real landing log is loaded in headless
//! Chromium (Debian's `chromium`, installed by scripts/setup.sh). A probe script, injected into
//! a copy of the page for the test only, writes every figure's rendered size and the number
//! of resources the page fetched into the DOM, which `--dump-dom` returns; a screenshot (in a
//! temporary directory, never in the repository) must not be blank. Without Chromium the
//! browser test says so and passes vacuously.

use std::path::Path;
use std::process::Command;

use opencv::core::{Mat, MatTraitConst, Vector};
use opencv::imgcodecs;
use quadd_logtools::report::read_log;

use crate::support::{
    TempDir, expect_code, expect_refused, instance, mkfifo, names_in, run_in, run_in_within,
    same_file_spellings, tiny_mcap,
};

const PROBE: &str = r"<script>
const out = [];
for (const svg of document.querySelectorAll('figure svg')) {
  const r = svg.getBoundingClientRect();
  let drawn = 0;
  for (const e of svg.querySelectorAll('path,polyline,polygon,rect,line')) {
    const b = e.getBBox();
    if (b.width > 0 || b.height > 0) drawn++;
  }
  out.push(svg.parentElement.id + ':' + Math.round(r.width) + ':' + Math.round(r.height) + ':' + drawn);
}
document.body.setAttribute('data-figures', out.join(';'));
document.body.setAttribute('data-resources', String(performance.getEntriesByType('resource').length));
</script>";

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser"].into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

fn browser(exe: &str, profile: &Path) -> Command {
    let mut c = Command::new(exe);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        "--no-first-run",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

#[test]
fn landing_report_renders_every_figure_offline_in_chromium() {
    // GIVEN a real landing log and its run summary
    let dir = TempDir::new("report");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--log",
            "land.mcap",
            "--summary",
            "land.json",
            "--instance",
            &instance("report"),
        ],
    );
    expect_code(&out, 0);
    // WHEN the report is written
    let out = run_in(&dir.0, &["report", "land.mcap"]);
    expect_code(&out, 0);
    let html = std::fs::read_to_string(dir.path("land.html")).unwrap();
    // THEN the page references nothing outside itself: no scripts, links, sources or URLs.
    for needle in [
        "<script", "<link", "src=", "href=", "url(", "@import", "http:", "https:",
    ] {
        assert!(!html.contains(needle), "the page contains {needle:?}");
    }
    let figures = html.matches("<figure").count();
    assert!(figures >= 15, "{figures} figures");
    assert!(html.len() < 3_000_000, "{} bytes", html.len());
    // The touchdown the page reports (measured from the logged truth) is the one the sim's
    // contact model measured (the run summary).
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path("land.json")).unwrap()).unwrap();
    let td = &summary["touchdown"];
    let (_, err, ne, speed) = read_log(&dir.path("land.mcap"))
        .unwrap()
        .touchdown
        .expect("a touchdown in the log");
    assert!(
        (ne[0] - td["x"].as_f64().unwrap()).abs() < 2e-3,
        "{ne:?} vs {td}"
    );
    assert!(
        (ne[1] - td["y"].as_f64().unwrap()).abs() < 2e-3,
        "{ne:?} vs {td}"
    );
    assert!(
        (err - td["x"].as_f64().unwrap().hypot(td["y"].as_f64().unwrap())).abs() < 2e-3,
        "{err} vs {td}"
    );
    assert!(
        (speed - td["speed"].as_f64().unwrap()).abs() < 0.05,
        "{speed} vs {td}"
    );

    let Some(exe) = chromium() else {
        eprintln!("chromium not installed (scripts/setup.sh installs it): browser part skipped");
        return;
    };
    // The page with the probe appended, in the browser.
    let probed = dir.path("probed.html");
    std::fs::write(&probed, html.replace("</body>", &format!("{PROBE}</body>"))).unwrap();
    let out = browser(exe, &dir.path("profile"))
        .arg("--dump-dom")
        .arg(format!("file://{}", probed.display()))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dom = String::from_utf8_lossy(&out.stdout);
    let attr = |name: &str| -> String {
        let key = format!("{name}=\"");
        let start = dom
            .find(&key)
            .unwrap_or_else(|| panic!("no {name} in the DOM"))
            + key.len();
        dom[start..start + dom[start..].find('"').unwrap()].to_string()
    };
    assert_eq!(attr("data-resources"), "0", "the page fetched resources");
    let probe = attr("data-figures");
    let rendered: Vec<&str> = probe.split(';').collect();
    assert_eq!(rendered.len(), figures, "{probe}");
    for f in rendered {
        let p: Vec<&str> = f.split(':').collect();
        let (w, h, drawn): (u32, u32, u32) = (
            p[1].parse().unwrap(),
            p[2].parse().unwrap(),
            p[3].parse().unwrap(),
        );
        assert!(w >= 300 && h >= 150, "figure {} rendered {w} x {h}", p[0]);
        assert!(drawn >= 3, "figure {} drew {drawn} visible elements", p[0]);
    }
    // A screenshot of the page is not blank.
    let shot = dir.path("report.png");
    let out = browser(exe, &dir.path("profile2"))
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1050,3000")
        .arg(format!("file://{}", dir.path("land.html").display()))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = std::fs::read(&shot).unwrap();
    let img =
        imgcodecs::imdecode(&Vector::<u8>::from_slice(&png), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert_eq!((img.cols(), img.rows()), (1050, 3000));
    let mut dark = 0usize;
    let mut total = 0usize;
    for r in 0..img.rows() {
        for c in 0..img.cols() {
            let v: u8 = *img.at_2d::<u8>(r, c).unwrap();
            total += 1;
            dark += usize::from(v < 200);
        }
    }
    let frac = dark as f64 / total as f64;
    assert!(
        frac > 0.03,
        "screenshot nearly blank: {frac:.3} of pixels drawn"
    );
    let _: &Mat = &img;
}

#[test]
fn report_of_a_paper_scenario_log_and_of_a_non_mcap_file() {
    let dir = TempDir::new("report-paper");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "1",
            "--log",
            "ex1.mcap",
            "--instance",
            &instance("report-paper"),
        ],
    );
    expect_code(&out, 0);
    let out = run_in(&dir.0, &["report", "ex1.mcap", "-o", "ex1.html"]);
    expect_code(&out, 0);
    let html = std::fs::read_to_string(dir.path("ex1.html")).unwrap();
    // A paper-profile log: no phases, no camera, but truth, estimate, commands and timing.
    assert!(html.contains("<td>example1</td>") && html.contains("<td>paper</td>"));
    assert!(
        !html.contains("mission_phase"),
        "a paper run has no mission phases"
    );
    assert!(html.matches("<figure").count() >= 15);
    std::fs::write(dir.path("bad.mcap"), "not an mcap").unwrap();
    let out = run_in(&dir.0, &["report", "bad.mcap"]);
    expect_code(&out, 2);
    assert!(!dir.path("bad.html").exists());
}

#[test]
fn report_refuses_an_output_that_is_its_input_however_spelled() {
    // GIVEN a valid MCAP log and every other spelling of it
    let dir = TempDir::new("report-same");
    tiny_mcap(&dir.path("s.mcap"));
    let log = std::fs::read(dir.path("s.mcap")).unwrap();
    // (the log is one a report is written of)
    expect_code(&run_in(&dir.0, &["report", "s.mcap", "-o", "ok.html"]), 0);
    std::fs::remove_file(dir.path("ok.html")).unwrap();
    for o in same_file_spellings(&dir.0, "s.mcap", "mcap") {
        let before = names_in(&dir.0);
        // WHEN the page is written over the log
        let out = run_in(&dir.0, &["report", "s.mcap", "-o", &o]);
        // THEN exit 2 naming -o and the spelling, and the log is untouched
        expect_refused(&out, &["-o", &o, "same file"]);
        assert_eq!(std::fs::read(dir.path("s.mcap")).unwrap(), log, "-o {o}");
        assert_eq!(names_in(&dir.0), before, "-o {o}");
    }
}

#[test]
fn report_refuses_non_regular_inputs_and_unwritable_outputs() {
    let dir = TempDir::new("report-bad-io");
    // A FIFO and a device as input: refused at once (never opened, never read whole).
    mkfifo(&dir.path("pipe.mcap"));
    let out = run_in_within(&dir.0, &["report", "pipe.mcap", "-o", "p.html"], 20);
    expect_refused(&out, &["pipe.mcap", "not a regular file"]);
    let out = run_in_within(&dir.0, &["report", "/dev/zero", "-o", "z.html"], 20);
    expect_refused(&out, &["/dev/zero", "not a regular file"]);
    assert_eq!(names_in(&dir.0), ["pipe.mcap"]);
    // A folder, a full device and a missing folder as output: bad arguments, exit 2.
    tiny_mcap(&dir.path("s.mcap"));
    let log = std::fs::read(dir.path("s.mcap")).unwrap();
    std::fs::create_dir(dir.path("folder")).unwrap();
    for o in ["folder", "/dev/full", "missing/x.html"] {
        let out = run_in_within(&dir.0, &["report", "s.mcap", "-o", o], 20);
        expect_refused(&out, &["-o", o]);
        assert_eq!(std::fs::read(dir.path("s.mcap")).unwrap(), log, "-o {o}");
    }
    assert_eq!(names_in(&dir.0), ["folder", "pipe.mcap", "s.mcap"]);
}

/// Runs `quadd report LOG -o LOG.html` in `dir`: (exit code, the page or "", stderr).
fn report_of(dir: &TempDir, log: &str) -> (Option<i32>, String, String) {
    let html = format!("{log}.html");
    let out = run_in(&dir.0, &["report", log, "-o", &html]);
    (
        out.status.code(),
        std::fs::read_to_string(dir.path(&html)).unwrap_or_default(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The text of the header row `name` of a report page.
fn row<'a>(html: &'a str, name: &str) -> &'a str {
    let key = format!("<tr><th>{name}</th><td>");
    let start = html
        .find(&key)
        .unwrap_or_else(|| panic!("no row {name} in the page"))
        + key.len();
    &html[start..start + html[start..].find("</td>").unwrap()]
}

/// A finished MCAP of `messages` on `topic` (JSON text each), with `meta` as `quadd`
/// metadata when given.
fn mcap_of(path: &Path, topic: &str, messages: &[String], meta: Option<&[(&str, &str)]>) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    if let Some(meta) = meta {
        w.write_metadata(&mcap::records::Metadata {
            name: "quadd".into(),
            metadata: meta
                .iter()
                .map(|(k, v)| ((*k).to_string(), (*v).to_string()))
                .collect(),
        })
        .unwrap();
    }
    if !messages.is_empty() {
        let ch = w
            .add_channel(0, topic, "json", &std::collections::BTreeMap::new())
            .unwrap();
        for (i, m) in messages.iter().enumerate() {
            let t = i as u64 * 5_000_000;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: i as u32,
                    log_time: t,
                    publish_time: t,
                },
                m.as_bytes(),
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn report_states_how_each_run_ended_and_never_says_completed_without_evidence() {
    let dir = TempDir::new("report-outcome");
    let sim = |log: &str, extra: &[&str]| {
        let inst = instance("report-outcome");
        let mut args = vec!["--sim", "--log", log, "--instance", &inst];
        args.extend_from_slice(extra);
        run_in(&dir.0, &args).status.code()
    };
    // GIVEN a completed run, a control-law failure (a 500 N·m pitch torque tumbles Example 2
    // through θ = π/2 at once), a run stopped by SIGINT, and the first run's log without its
    // closing outcome record (as older quadd wrote it)
    assert_eq!(
        sim("ok.mcap", &["--scenario", "example1", "--duration", "1"]),
        Some(0)
    );
    std::fs::write(
        dir.path("law.toml"),
        // Dormand–Prince's short steps meet the Euler singularity inside a tick; with Radau's
        // tick-long steps the tick's tilt failsafe ends this run first (another outcome).
        "[mission]\nexample2_torque_nm = [0.0, 500.0, 0.0]\nexample2_torque_start_s = 0.5\n\n\
         [sim]\nintegrator = \"dopri5\"\n",
    )
    .unwrap();
    let law = [
        "--scenario",
        "example2",
        "--duration",
        "3",
        "--config",
        "law.toml",
    ];
    assert_eq!(sim("law.mcap", &law), Some(1));
    let inst = instance("report-sigint");
    let child = crate::support::quadd()
        .current_dir(&dir.0)
        .args([
            "--sim",
            "--realtime",
            "--scenario",
            "example1",
            "--duration",
            "120",
        ])
        .args(["--log", "int.mcap", "--instance", &inst])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while std::fs::metadata(dir.path("int.mcap")).map_or(0, |m| m.len()) < 20_000 {
        assert!(
            t0.elapsed().as_secs() < 60,
            "the real-time run never logged"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    {
        let bytes = std::fs::read(dir.path("ok.mcap")).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(dir.path("old.mcap")).unwrap(),
        ))
        .unwrap();
        for r in mcap::read::LinearReader::new(&bytes).unwrap() {
            if let mcap::records::Record::Metadata(m) = r.unwrap()
                && m.name == "quadd"
            {
                w.write_metadata(&m).unwrap();
            }
        }
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            w.write(&m.unwrap()).unwrap();
        }
        w.finish().unwrap();
    }
    // WHEN each is reported THEN the outcome is the one the run had
    let (code, html, _) = report_of(&dir, "ok.mcap");
    assert_eq!(code, Some(0));
    assert_eq!(row(&html, "outcome"), "completed: mission met (exit 0)");
    let (code, html, _) = report_of(&dir, "law.mcap");
    assert_eq!(code, Some(0));
    let o = row(&html, "outcome");
    assert!(
        o.starts_with("FAILED: control-law failure (exit 1)") && o.contains("Euler singularity"),
        "{o}"
    );
    let (code, html, _) = report_of(&dir, "int.mcap");
    assert_eq!(code, Some(0));
    let o = row(&html, "outcome");
    assert!(
        o.starts_with("stopped by a signal (exit 0)") && o.contains("signal 2"),
        "{o}"
    );
    let (code, html, _) = report_of(&dir, "old.mcap");
    assert_eq!(code, Some(0));
    let o = row(&html, "outcome");
    assert!(
        o.starts_with("unknown: this log does not record how its run ended"),
        "{o}"
    );
}

#[test]
fn report_of_a_converted_and_of_an_empty_log_invents_no_run() {
    let dir = TempDir::new("report-conv");
    // GIVEN a tlog of 50 heartbeats 10 ms apart converted to MCAP, and an MCAP with no message
    std::fs::write(dir.path("hb.tlog"), crate::support::tiny_tlog(50)).unwrap();
    expect_code(&run_in(&dir.0, &["convert", "hb.tlog", "-o", "hb.mcap"]), 0);
    mcap_of(&dir.path("empty.mcap"), "/x", &[], None);
    // WHEN they are reported
    let (code, conv, _) = report_of(&dir, "hb.mcap");
    assert_eq!(code, Some(0));
    let (code, empty, err) = report_of(&dir, "empty.mcap");
    assert_eq!(code, Some(0));
    // THEN the converted log is one, with its real time span (49 × 10 ms), and neither page
    // claims an outcome, a 1 s duration, a lockstep run or a negative zero
    assert_eq!(
        row(&conv, "outcome"),
        "— (a converted MAVLink log: no quadd run, no outcome)"
    );
    let span = row(&conv, "duration");
    assert!(
        span.starts_with("0.49 s between the first and the last message (50 messages"),
        "{span}"
    );
    assert!(span.contains("converted MAVLink log"), "{span}");
    assert_eq!(row(&empty, "outcome"), "— (empty log: no messages)");
    assert_eq!(row(&empty, "duration"), "— (empty log: no messages)");
    assert!(err.contains("no messages"), "{err}");
    for page in [&conv, &empty] {
        assert!(!page.contains("completed"));
        assert!(!page.contains("1.00 s"));
        assert!(!page.contains("ockstep"));
        assert!(!page.contains("-0.00") && !page.contains("−0.00"));
    }
}

#[test]
fn report_counts_undecodable_messages_and_refuses_a_log_where_none_decodes() {
    let dir = TempDir::new("report-undec");
    // GIVEN a log whose 200 /control/command messages are not quadd's format, and one where
    // they sit beside 10 good events
    let bad: Vec<String> = (0..200).map(|i| format!("{{\"i\":{i}}}")).collect();
    let meta = [("scenario", "hover")];
    mcap_of(&dir.path("bad.mcap"), "/control/command", &bad, Some(&meta));
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(dir.path("mixed.mcap")).unwrap(),
    ))
    .unwrap();
    let cmd = w
        .add_channel(
            0,
            "/control/command",
            "json",
            &std::collections::BTreeMap::new(),
        )
        .unwrap();
    let ev = w
        .add_channel(0, "/events", "json", &std::collections::BTreeMap::new())
        .unwrap();
    for i in 0..210u32 {
        let (ch, data) = if i < 200 {
            (cmd, bad[i as usize].clone())
        } else {
            (
                ev,
                format!("{{\"t\":{i},\"kind\":\"mode_switch\",\"value\":2}}"),
            )
        };
        let t = u64::from(i) * 5_000_000;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i,
                log_time: t,
                publish_time: t,
            },
            data.as_bytes(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    // WHEN they are reported
    let (code, _, err) = report_of(&dir, "bad.mcap");
    // THEN nothing decoding is a bad input (exit 2, no page), saying why
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("none of its 200 messages"), "{err}");
    assert!(!dir.path("bad.mcap.html").exists());
    // and the mixed log is drawn, counting the 200 apart on stderr and on the page
    let (code, html, err) = report_of(&dir, "mixed.mcap");
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("200 messages did not decode"), "{err}");
    assert!(
        row(&html, "undecodable").contains("/control/command: 200 of 200"),
        "{html}"
    );
    assert!(
        html.contains("200 /control/command messages in this log, 200 of them undecodable"),
        "the page says there are none"
    );
    assert!(!html.contains("No /control/command in this log"));
}

#[test]
fn report_names_a_damaged_index_and_summary_and_reads_the_messages() {
    let dir = TempDir::new("report-index");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "example1",
            "--duration",
            "2",
            "--log",
            "ok.mcap",
            "--instance",
            &instance("report-index"),
        ],
    );
    expect_code(&out, 0);
    let (damaged, _) = damage_index_and_summary(&dir.path("ok.mcap"), &dir.path("bad.mcap"));
    assert!(damaged);
    let (code, good, err) = report_of(&dir, "ok.mcap");
    assert_eq!(code, Some(0), "{err}");
    let (code, html, err) = report_of(&dir, "bad.mcap");
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("message index is damaged") && err.contains("not used"),
        "{err}"
    );
    let d = row(&html, "log damage");
    assert!(
        d.contains("message index is damaged") && d.contains("summary section is damaged"),
        "{d}"
    );
    // The messages were intact: the same plots.
    let figs = |h: &str| h[h.find("<h2>Path").unwrap()..].to_string();
    assert_eq!(figs(&html), figs(&good));
}

/// Copies the MCAP `src` to `dst` flipping one bit in the log time of its first message
/// index entry and one in its summary's first schema record. Returns whether both were found,
/// and the offset of the index flip.
pub fn damage_index_and_summary(src: &Path, dst: &Path) -> (bool, usize) {
    let mut b = std::fs::read(src).unwrap();
    let (mut pos, mut index, mut schema, mut past_data) = (8usize, None, None, false);
    while pos + 9 <= b.len() - 8 {
        let op = b[pos];
        let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
        match op {
            0x07 if index.is_none() => index = Some(pos + 9 + 6),
            0x0F => past_data = true,
            0x03 if past_data && schema.is_none() => schema = Some(pos + 9 + len - 3),
            _ => {}
        }
        pos += 9 + len;
    }
    let (Some(i), Some(s)) = (index, schema) else {
        return (false, 0);
    };
    b[i] ^= 0x02;
    b[s] ^= 0x10;
    std::fs::write(dst, b).unwrap();
    (true, i)
}
