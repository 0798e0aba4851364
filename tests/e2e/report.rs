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
use quadd_daemon::report::{read_log, touchdown};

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
    let (_, err, ne, speed) = touchdown(
        read_log(&dir.path("land.mcap"))
            .unwrap()
            .truth
            .as_ref()
            .unwrap(),
    )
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
