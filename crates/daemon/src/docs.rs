//! The user's reference generated from the code: shell completions and the man page from the
//! clap definitions ([`crate::cli`]), and the generated pages of `docs/` — the command line
//! from clap, the configuration from [`quadd_config::KEYS`] and the defaults, the log topics
//! from the recorder's JSON Schemas ([`quadd_log::recorder::schemas`]) and the shared-memory
//! services from [`quadd_log::topics`] with the payloads' real layout (`offset_of!`, `size_of`).
//!
//! One command regenerates the pages: `make docs` (`quadd docs --out docs`, a hidden
//! subcommand). The end-to-end test `docs::committed_docs_match_the_code` fails when the
//! committed pages differ from what the code generates, and prints that command.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use clap::CommandFactory;
use iceoryx2::prelude::ZeroCopySend;

use crate::cli::{Cli, ShellArg};
use quadd_config::{Config, KEYS, SECTIONS};
use quadd_log::topics::{
    self, CameraFrame, CommandSample, EventKind, ImuPayload, MarkerSample, PoseSample, StateSample,
    TimingSample, Topic,
};

/// The command that regenerates the generated pages of `docs/`.
pub const REGENERATE: &str = "make docs";

/// Header of every generated page.
fn header(title: &str) -> String {
    format!(
        "# {title}\n\n<!-- Generated from the code by `{REGENERATE}` (quadd docs --out docs). \
         Do not edit: change the code and regenerate. -->\n\n"
    )
}

/// The completion script of `shell` for `quadd`.
pub fn completions(shell: ShellArg) -> Vec<u8> {
    let mut cmd = Cli::command();
    let shell = match shell {
        ShellArg::Bash => clap_complete::Shell::Bash,
        ShellArg::Zsh => clap_complete::Shell::Zsh,
        ShellArg::Fish => clap_complete::Shell::Fish,
    };
    let mut buf = Vec::new();
    clap_complete::generate(shell, &mut cmd, "quadd", &mut buf);
    buf
}

/// The man page quadd(1) as roff.
pub fn man_page() -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    clap_mangen::Man::new(Cli::command()).render(&mut buf)?;
    Ok(buf)
}

/// Every generated page: (file name inside `docs/`, contents).
pub fn pages() -> Vec<(&'static str, String)> {
    vec![
        ("cli.md", cli_page()),
        ("configuration.md", configuration_page()),
        ("log-topics.md", log_topics_page()),
        ("shared-memory.md", shared_memory_page()),
        ("summary.md", summary_page()),
    ]
}

/// Writes every generated page into `dir` (created if missing).
pub fn write_pages(dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    for (name, text) in pages() {
        let mut f = std::fs::File::create(dir.join(name))?;
        f.write_all(text.as_bytes())?;
    }
    Ok(())
}

/// Text fit for one cell of a Markdown table: one line, `|` escaped, and `<`, `>` outside
/// code spans written as entities (so `<instance>` is not taken for HTML).
fn cell(s: &str) -> String {
    let one_line = s.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut out = String::with_capacity(one_line.len());
    let mut in_code = false;
    for c in one_line.chars() {
        match c {
            '`' => {
                in_code = !in_code;
                out.push(c);
            }
            '|' => out.push_str("\\|"),
            '<' if !in_code => out.push_str("&lt;"),
            '>' if !in_code => out.push_str("&gt;"),
            _ => out.push(c),
        }
    }
    out
}

/// The unit in a documentation text: the first bracketed group that names one (`[m/s]`,
/// `[N m]`, `[1]`), skipping ranges and lists (`[1..100]`, `[0, 1]`).
pub fn bracketed_unit(doc: &str) -> Option<&str> {
    let mut rest = doc;
    while let Some(i) = rest.find('[') {
        let after = &rest[i + 1..];
        let j = after.find(']')?;
        let inside = after[..j].trim();
        let is_unit = !inside.contains("..")
            && !inside.contains(',')
            && (inside == "1" || inside.chars().any(char::is_alphabetic));
        if is_unit {
            return Some(inside);
        }
        rest = &after[j + 1..];
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Command line.

fn cli_page() -> String {
    let mut root = Cli::command();
    root.build();
    let mut s = header("quadd command line");
    let about = root
        .get_long_about()
        .or(root.get_about())
        .map(ToString::to_string)
        .unwrap_or_default();
    let (intro, exit_codes) = match about.find("Exit codes:") {
        Some(i) => (about[..i].trim().to_string(), about[i..].trim().to_string()),
        None => (about.trim().to_string(), String::new()),
    };
    s += &intro;
    s += "\n\nOne TOML file configures a run ([configuration.md](configuration.md)); the flags \
          below override it. A run writes the MCAP log of [log-topics.md](log-topics.md) and \
          publishes the iceoryx2 services of [shared-memory.md](shared-memory.md).\n\n";
    s += "## Exit codes\n\n| code | meaning |\n| --- | --- |\n";
    let codes = exit_codes.trim_start_matches("Exit codes:").trim();
    for part in codes.trim_end_matches('.').split("; ") {
        let part = part.trim();
        if let Some((code, meaning)) = part.split_once(' ') {
            let _ = writeln!(s, "| {code} | {} |", cell(meaning));
        }
    }
    if let Some(after) = root.get_after_help() {
        let _ = write!(s, "\n## Examples\n\n```sh\n");
        for line in after.to_string().lines().skip(1) {
            let _ = writeln!(s, "{}", line.trim());
        }
        s += "```\n";
    }
    s += "\n## Shell completions and man page\n\n```sh\nquadd completions bash > \
          ~/.local/share/bash-completion/completions/quadd\nquadd completions zsh > \
          ~/.zfunc/_quadd      # a directory of $fpath\nquadd completions fish > \
          ~/.config/fish/completions/quadd.fish\nquadd man | man -l -\n```\n";
    command_section(&mut s, &root, "quadd");
    for sub in root.get_subcommands() {
        if sub.is_hide_set() || sub.get_name() == "help" {
            continue;
        }
        command_section(&mut s, sub, &format!("quadd {}", sub.get_name()));
    }
    s
}

fn command_section(s: &mut String, cmd: &clap::Command, title: &str) {
    let _ = write!(s, "\n## `{title}`\n\n");
    if title == "quadd" {
        s.push_str(
            "The runs: exactly one of `--sim`, `--hardware DEVICE` or `--print-config`.\n\n",
        );
    } else if let Some(a) = cmd.get_long_about().or(cmd.get_about()) {
        let _ = write!(s, "{}\n\n", a.to_string().trim());
    }
    let mut c = cmd.clone();
    let usage = c.render_usage().to_string();
    let usage = usage.trim_start_matches("Usage:").trim();
    let _ = write!(s, "```\n{usage}\n```\n\n");
    if title == "quadd" {
        let subs: Vec<String> = cmd
            .get_subcommands()
            .filter(|c| !c.is_hide_set() && c.get_name() != "help")
            .map(|c| {
                format!(
                    "| [`{}`](#quadd-{}) | {} |",
                    c.get_name(),
                    c.get_name(),
                    cell(&c.get_about().map(ToString::to_string).unwrap_or_default())
                )
            })
            .collect();
        if !subs.is_empty() {
            let _ = write!(
                s,
                "| subcommand | what it does |\n| --- | --- |\n{}\n\n",
                subs.join("\n")
            );
        }
    }
    let rows: Vec<String> = cmd
        .get_arguments()
        .filter(|a| !a.is_hide_set())
        .filter(|a| !matches!(a.get_id().as_str(), "help" | "version"))
        .map(arg_row)
        .collect();
    if !rows.is_empty() {
        let _ = write!(
            s,
            "| argument | default | meaning |\n| --- | --- | --- |\n{}\n",
            rows.join("\n")
        );
    }
}

fn arg_row(a: &clap::Arg) -> String {
    let values = a
        .get_value_names()
        .map(|v| {
            v.iter()
                .map(|n| format!("<{n}>"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .unwrap_or_default();
    let takes_value = a.get_num_args().is_some_and(|n| n.takes_values());
    let name = match a.get_long() {
        Some(l) if takes_value => format!("`--{l} {values}`"),
        Some(l) => format!("`--{l}`"),
        None => format!("`{values}`"),
    };
    let default = if takes_value {
        a.get_default_values()
            .iter()
            .map(|v| format!("`{}`", v.to_string_lossy()))
            .collect::<Vec<_>>()
            .join(", ")
    } else {
        String::new()
    };
    let mut help = a
        .get_long_help()
        .or(a.get_help())
        .map(ToString::to_string)
        .unwrap_or_default();
    let possible: Vec<String> = a
        .get_possible_values()
        .iter()
        .filter(|p| !p.is_hide_set())
        .map(|p| match p.get_help() {
            Some(h) => format!(
                "`{}`: {}",
                p.get_name(),
                h.to_string().trim_end_matches('.')
            ),
            None => format!("`{}`", p.get_name()),
        })
        .collect();
    if !possible.is_empty() && takes_value {
        if !help.ends_with('.') {
            help.push('.');
        }
        let _ = write!(help, " Values: {}.", possible.join("; "));
    }
    format!("| {} | {} | {} |", cell(&name), cell(&default), cell(&help))
}

// ---------------------------------------------------------------------------------------------
// Configuration.

/// Units a key's name may end in, longest first: (suffix, unit).
const NAME_UNITS: &[(&str, &str)] = &[
    ("_n_s_per_m", "N s/m"),
    ("_nm_per_rad", "N m/rad"),
    ("_rad_s2", "rad/s^2"),
    ("_rad_s", "rad/s"),
    ("_m_s2", "m/s^2"),
    ("_m_s", "m/s"),
    ("_bytes", "bytes"),
    ("_ticks", "ticks"),
    ("_frames", "frames"),
    ("_rad", "rad"),
    ("_deg", "deg"),
    ("_hz", "Hz"),
    ("_px", "px"),
    ("_ms", "ms"),
    ("_us", "µs"),
    ("_s", "s"),
    ("_m", "m"),
];

/// The unit of configuration key `key` documented as `doc` with default `value`: the first
/// bracketed unit of the documentation (`[m/s]`), else the unit its name ends in (`_s`, `_m`,
/// `_hz`, ...), else what the value is (`bool`, `text`, `1` for a dimensionless number).
pub fn config_unit(key: &str, doc: &str, value: &toml::Value) -> String {
    if let Some(unit) = bracketed_unit(doc) {
        return unit.to_string();
    }
    if let Some((_, unit)) = NAME_UNITS.iter().find(|(suffix, _)| key.ends_with(suffix)) {
        return (*unit).to_string();
    }
    let scalar = match value {
        toml::Value::Array(a) => a.first().unwrap_or(value),
        v => v,
    };
    match scalar {
        toml::Value::Boolean(_) => "bool".into(),
        toml::Value::String(_) => "text".into(),
        _ => "1".into(),
    }
}

fn configuration_page() -> String {
    let table = toml::Table::try_from(Config::default()).unwrap_or_default();
    let mut s = header("Configuration");
    s += "One TOML file (`quadd --config FILE`), sections in the order below. Every key has a \
          default, so a file names only what it changes; unknown keys, wrong types and \
          out-of-range values are errors that name the file, the line and the key (exit 2). \
          Command-line flags override the file ([cli.md](cli.md)). `quadd --print-config` \
          prints this whole table as a TOML file with the units as comments:\n\n\
          ```sh\nquadd --print-config > quadd.toml\n```\n\n\
          Units are SI; frames NED (inertial, z down, altitude h = −z) and FRD (body). The \
          unit column is `1` for a dimensionless number, `bool` for on/off and `text` for a \
          name or a path.\n";
    for section in SECTIONS {
        let _ = write!(
            s,
            "\n## [{section}]\n\n| key | default | unit | meaning |\n| --- | --- | --- | --- |\n"
        );
        let values = table.get(section).and_then(toml::Value::as_table);
        for (sec, key, doc) in KEYS {
            if *sec != section {
                continue;
            }
            let Some(v) = values.and_then(|t| t.get(*key)) else {
                // Keys without a fixed default: `[truth]`'s (unset = `[vehicle]`'s) and the
                // link's normalization (unset = derived from the vehicle).
                let unit = bracketed_unit(doc).unwrap_or("1");
                let _ = writeln!(
                    s,
                    "| `{section}.{key}` | unset | {} | {} |",
                    cell(unit),
                    cell(doc)
                );
                continue;
            };
            let _ = writeln!(
                s,
                "| `{section}.{key}` | `{}` | {} | {} |",
                cell(&v.to_string()),
                cell(&config_unit(key, doc, v)),
                cell(doc)
            );
        }
    }
    s
}

// ---------------------------------------------------------------------------------------------
// Log topics.

/// The iceoryx2 topics also published in shared memory.
fn on_shared_memory(topic: &str) -> bool {
    topics::PUBLISHED.iter().any(|t| t.log == topic) || topic == topics::CAMERA_IMAGE.log
}

fn summary_page() -> String {
    use crate::summary::{FIELDS, Runs};
    let mut s = header("The run summary (`--summary FILE.json`)");
    s += "Every run asked for `--summary FILE.json` writes one JSON object, whatever ends it \
          (written to a temporary name beside the file and renamed when whole). The keys are \
          declared once in the code (`quadd_daemon::summary::FIELDS`), this page is generated \
          from that declaration, and the end-to-end tests compare the declaration with the \
          summaries real runs write.\n\n\
          Runs: **paper** — `quadd --sim --scenario example1|example2|example3`; **vision** — \
          `quadd --sim --scenario hover|landing` (the default); **hardware** — `quadd --hardware` \
          that armed and flew; **hardware, not flown** — `quadd --hardware` that ended before the \
          take-off (no heartbeat, pre-arm checks failed, ARM refused, a signal); **emulate** — \
          `quadd emulate`, written when it stops. Nested objects are written `parent.key`, the \
          objects of an array `parent[].key`. Units are SI, frames NED (inertial) and FRD \
          (body), as in the logs ([log-topics.md](log-topics.md)). *Sometimes* marks keys only \
          some of those runs write (a scenario, `--camera`, `--gcs`).\n\n\
          Python's `quadrs` results use these names ([python.md](python.md)).\n\n";
    s += "| key | runs | meaning |\n| --- | --- | --- |\n";
    for fd in FIELDS {
        let runs = if fd.runs == Runs::RUN {
            "every run of the stack".to_string()
        } else {
            fd.runs.names()
        };
        let _ = writeln!(
            s,
            "| `{}` | {}{} | {} |",
            fd.key,
            runs,
            if fd.optional { " (sometimes)" } else { "" },
            cell(fd.meaning)
        );
    }
    s
}

fn log_topics_page() -> String {
    let mut s = header("Log topics (MCAP)");
    s += "Every run writes one MCAP file (`--log FILE.mcap`, default `quadd-<scenario>.mcap`) \
          with zstd-compressed chunks, readable by the standard MCAP readers (Rust, Python, \
          Foxglove) without project code. Messages are JSON (`message_encoding = \"json\"`) with \
          a JSON Schema (schema encoding `jsonschema`), reproduced below. Numbers are written \
          in shortest round-trip form, so every f64 reads back bit for bit. The effective \
          configuration (TOML), scenario, seed, profile and version are written first as the \
          MCAP metadata record `quadd`. When the run ends, the last record before the summary \
          is the metadata record `quadd.outcome`: how it ended (`stop`: `completed`, \
          `mission_failed`, `signal`, `failsafe`, `control_law_failure`, `config_error`, or a \
          hardware step before the take-off such as `prearm_failed`), its `exit_code` and a \
          `reason`; `quadd report` states it, and says the outcome is unknown for a log without \
          it (an older quadd, a run killed by SIGKILL).\n\n\
          Conventions: `t` is the time the data is valid for, in seconds since the start of \
          the run (simulated time in `--sim`, monotonic time on hardware); SI units; inertial \
          frame NED (x north, y east, z down; altitude h = −z), body frame FRD (x forward, y \
          right, z down); Euler angles φ θ ψ in the ZYX sequence of the paper's eq. (6); the \
          state order `x y z vx vy vz phi theta psi p q r`.\n\n\
          Rates: the state, command, IMU, timing and pose topics once per loop tick (200 Hz); \
          `/vision/marker` and `/vision/detection` once per processed camera frame; `/baro` \
          once per barometer sample; `/camera/image` every `log.image_every_n_frames`-th \
          processed frame; `/events` once per event. `/truth/state` only in simulation; \
          `/baro`, `/vision/detection` and `/camera/image` in the vision scenarios (`hover`, \
          `landing`). In Python, `quadrs.read_log(path)` returns `{topic: {field: ndarray}}` \
          ([python.md](python.md)).\n\n\
          | topic | schema | shared memory |\n| --- | --- | --- |\n";
    let schemas = quadd_log::recorder::schemas();
    let mut seen: Vec<(&str, &serde_json::Value)> = Vec::new();
    for (topic, name, _) in &schemas {
        let shm = if on_shared_memory(topic) {
            format!("`quadd/<instance>/{}`", topic.trim_start_matches('/'))
        } else {
            "—".into()
        };
        let _ = writeln!(s, "| [`{topic}`](#{}) | `{name}` | {shm} |", anchor(topic));
    }
    for (topic, name, schema) in &schemas {
        let _ = write!(s, "\n## `{topic}`\n\n");
        if let Some(first) = seen.iter().find(|(_, sch)| *sch == schema) {
            let _ = writeln!(
                s,
                "Schema `{name}`, the same as [`{}`](#{}).",
                first.0,
                anchor(first.0)
            );
            continue;
        }
        seen.push((topic, schema));
        let _ = write!(s, "Schema `{name}`");
        if let Some(d) = schema.get("description").and_then(|d| d.as_str()) {
            let _ = write!(s, ": {d}");
        }
        s += ".\n\n| field | type | unit and meaning |\n| --- | --- | --- |\n";
        let mut rows = Vec::new();
        schema_rows(schema, "", &mut rows);
        // `t` first, the rest in the schema's (alphabetical) order.
        rows.sort_by_key(|(field, _, _)| field != "t");
        for (field, ty, desc) in rows {
            let _ = writeln!(s, "| `{field}` | {ty} | {} |", cell(&desc));
        }
        if *topic == topics::EVENTS.log {
            s += "\n| `kind` | meaning and `value` |\n| --- | --- |\n";
            for k in EVENT_KINDS {
                let mut doc = event_doc(k).1.to_string();
                if k == EventKind::Phase {
                    let phases: Vec<String> = quadd_controller::mission::Phase::ALL
                        .iter()
                        .map(|p| format!("{} `{}`", *p as u8, p.name()))
                        .collect();
                    let _ = write!(doc, " {}", phases.join(", "));
                }
                let _ = writeln!(s, "| `{}` | {} |", k.name(), cell(&doc));
            }
        }
        let pretty = serde_json::to_string_pretty(schema).unwrap_or_default();
        let _ = write!(
            s,
            "\n<details><summary>JSON Schema</summary>\n\n```json\n{pretty}\n```\n\n</details>\n"
        );
    }
    s
}

/// Every event kind, in the order of [`event_doc`]'s indices.
const EVENT_KINDS: [EventKind; 13] = [
    EventKind::ModeSwitch,
    EventKind::Phase,
    EventKind::TiltLimit,
    EventKind::EstimatorInvalid,
    EventKind::DeadlineMisses,
    EventKind::ImageLoggingStopped,
    EventKind::Stop,
    EventKind::LinkLost,
    EventKind::Armed,
    EventKind::CameraStopped,
    EventKind::LandTimeout,
    EventKind::VehicleMode,
    EventKind::AutopilotTookOver,
];

/// (index in [`EVENT_KINDS`], what an event of `kind` means and what its `value` is). The
/// match is exhaustive, so a new kind cannot be left undocumented; a test checks the indices.
fn event_doc(kind: EventKind) -> (usize, &'static str) {
    match kind {
        EventKind::ModeSwitch => (
            0,
            "the supervisor switched mode; value: the new mode (1 or 2)",
        ),
        EventKind::Phase => (
            1,
            "vision scenarios: the mission entered a phase; value: its index:",
        ),
        EventKind::TiltLimit => (
            2,
            "failsafe: tilt beyond `failsafe.max_tilt_rad`, the run aborts; value: the tilt [rad]",
        ),
        EventKind::EstimatorInvalid => (
            3,
            "failsafe: the estimate is invalid; value: the reason (0 non-finite, 1 IMU silent, \
             2 barometer gated, 3 climb rate inconsistent; null in the paper profile, which \
             aborts)",
        ),
        EventKind::DeadlineMisses => (
            4,
            "failsafe: `failsafe.max_consecutive_deadline_misses` reached; value: the count",
        ),
        EventKind::ImageLoggingStopped => (
            5,
            "camera images are no longer logged after the deadline-miss failsafe; value: the \
             images queued until then",
        ),
        EventKind::Stop => (
            6,
            "SIGINT or SIGTERM asked the run to stop; value: the signal",
        ),
        EventKind::LinkLost => (
            7,
            "failsafe (`--hardware`): the link to the vehicle was lost, exit 1; value: 0",
        ),
        EventKind::Armed => (
            8,
            "`--hardware`: the vehicle accepted (value 1) or refused (0) the arm command",
        ),
        EventKind::CameraStopped => (
            9,
            "`--camera`: the capture stopped (end of file, device gone); value: frames delivered",
        ),
        EventKind::LandTimeout => (
            10,
            "failsafe (`--hardware`): no disarm within `failsafe.land_timeout_s` (30 s) of the land request (first \
             SIGINT/SIGTERM), forced disarm, exit 1; value: the time-out [s]",
        ),
        EventKind::VehicleMode => (
            11,
            "`--hardware`: the vehicle's HEARTBEAT showed a new flight mode; value: its \
             `custom_mode` (the summary's `autopilot.modes` has the names)",
        ),
        EventKind::AutopilotTookOver => (
            12,
            "failsafe (`--hardware`): the vehicle left the profile's flight mode on its own (its \
             failsafe, the pilot); quadd stops commanding, exit 1; value: the new custom mode",
        ),
    }
}

/// The Markdown anchor of a heading `` `topic` `` (GitHub's rule: lower case, punctuation but
/// `-` and `_` dropped).
fn anchor(heading: &str) -> String {
    heading
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == '-' || *c == '_')
        .collect::<String>()
        .to_lowercase()
}

/// Flattens a JSON Schema's properties into (dotted field, type, description) rows.
fn schema_rows(schema: &serde_json::Value, prefix: &str, rows: &mut Vec<(String, String, String)>) {
    let Some(props) = schema.get("properties").and_then(|p| p.as_object()) else {
        return;
    };
    for (k, v) in props {
        let field = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let ty = type_of(v);
        let desc = v
            .get("description")
            .and_then(|d| d.as_str())
            .unwrap_or_default()
            .to_string();
        let nested = v.get("properties").is_some();
        if !nested {
            rows.push((field.clone(), ty, desc));
        }
        schema_rows(v, &field, rows);
        if let Some(items) = v.get("items")
            && items.get("properties").is_some()
        {
            schema_rows(items, &format!("{field}[]"), rows);
        }
    }
}

fn type_of(v: &serde_json::Value) -> String {
    if let Some(types) = v.get("type").and_then(|t| t.as_array()) {
        let names: Vec<&str> = types.iter().filter_map(|t| t.as_str()).collect();
        return names.join(" or ");
    }
    let ty = v.get("type").and_then(|t| t.as_str()).unwrap_or("any");
    if ty != "array" {
        return ty.into();
    }
    let inner = v.get("items").map_or_else(|| "any".into(), type_of);
    match (v.get("minItems"), v.get("maxItems")) {
        (Some(a), Some(b)) if a == b => format!("{inner}[{a}]"),
        _ => format!("{inner}[]"),
    }
}

// ---------------------------------------------------------------------------------------------
// Shared memory.

/// One field of a `#[repr(C)]` payload: name, C type, byte offset, unit and meaning.
struct Field {
    name: &'static str,
    c_type: &'static str,
    offset: usize,
    doc: &'static str,
}

/// One payload type: its iceoryx2 type name, size and fields.
struct Payload {
    rust: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

fn payload<T: ZeroCopySend>(rust: &'static str, fields: Vec<Field>) -> Payload {
    Payload {
        rust,
        // SAFETY: `type_name` only returns the `#[type_name]` string of the derive; the
        // safety contract is the implementer's (layout), which the derive upholds.
        type_name: unsafe { <T as ZeroCopySend>::type_name() },
        size: std::mem::size_of::<T>(),
        align: std::mem::align_of::<T>(),
        fields,
    }
}

macro_rules! field {
    ($t:ty, $f:ident, $c:expr, $doc:expr) => {
        Field {
            name: stringify!($f),
            c_type: $c,
            offset: std::mem::offset_of!($t, $f),
            doc: $doc,
        }
    };
}

fn payloads() -> Vec<Payload> {
    vec![
        payload::<StateSample>(
            "StateSample",
            vec![
                field!(StateSample, t, "double", "[s] since start"),
                field!(
                    StateSample,
                    state,
                    "double[12]",
                    "pinned order x y z [m] NED, vx vy vz [m/s] NED, phi theta psi [rad] (ZYX \
                     Euler, eq. 6), p q r [rad/s] FRD body rates"
                ),
            ],
        ),
        payload::<CommandSample>(
            "CommandSample",
            vec![
                field!(CommandSample, t, "double", "[s] since start"),
                field!(CommandSample, u, "double", "total thrust [N] along −z_b"),
                field!(
                    CommandSample,
                    moments,
                    "double[3]",
                    "body moments M_alpha M_beta M_gamma [N m], FRD"
                ),
                field!(
                    CommandSample,
                    omega,
                    "double[4]",
                    "rotor speeds Omega_1..Omega_4 [rad/s], rotor order of the paper's Fig. 2"
                ),
                field!(
                    CommandSample,
                    mode,
                    "uint32",
                    "control mode: 1 (Lemma 1 + 2) or 2 (linear state feedback)"
                ),
                field!(
                    CommandSample,
                    saturated,
                    "uint32",
                    "1 when the allocation saturated a rotor, else 0"
                ),
            ],
        ),
        payload::<MarkerSample>(
            "MarkerSample",
            vec![
                field!(
                    MarkerSample,
                    t,
                    "double",
                    "capture time of the frame [s] since start"
                ),
                field!(
                    MarkerSample,
                    position_ned_m,
                    "double[3]",
                    "marker centre relative to the vehicle [m], NED (zeros when not visible)"
                ),
                field!(
                    MarkerSample,
                    reproj_err_px,
                    "double",
                    "RMS corner reprojection error [px] (0 when not visible)"
                ),
                field!(
                    MarkerSample,
                    id,
                    "int32",
                    "ArUco id of the marker (−1 when none)"
                ),
                field!(
                    MarkerSample,
                    visible,
                    "uint32",
                    "1 when the marker was detected in this frame, else 0"
                ),
            ],
        ),
        payload::<ImuPayload>(
            "ImuPayload",
            vec![
                field!(ImuPayload, t, "double", "sample time [s] since start"),
                field!(ImuPayload, gyro, "double[3]", "angular rate [rad/s], FRD"),
                field!(
                    ImuPayload,
                    accel,
                    "double[3]",
                    "specific force [m/s^2], FRD (about [0, 0, −g] at rest, level)"
                ),
                field!(ImuPayload, mag, "double[3]", "magnetic field [gauss], FRD"),
            ],
        ),
        payload::<TimingSample>(
            "TimingSample",
            vec![
                field!(
                    TimingSample,
                    t,
                    "double",
                    "the tick's nominal time [s] since start"
                ),
                field!(
                    TimingSample,
                    period_us,
                    "double",
                    "time since the previous tick started [µs] (simulated period in lockstep)"
                ),
                field!(
                    TimingSample,
                    compute_us,
                    "double",
                    "wall-clock time spent in the tick's stages [µs]"
                ),
                field!(TimingSample, tick, "uint64", "tick index since start"),
                field!(
                    TimingSample,
                    deadline_miss,
                    "uint32",
                    "1 when the tick missed its deadline, else 0"
                ),
                field!(TimingSample, reserved, "uint32", "padding, always 0"),
            ],
        ),
        payload::<PoseSample>(
            "PoseSample",
            vec![
                field!(PoseSample, t, "double", "[s] since start"),
                field!(
                    PoseSample,
                    position_ned_m,
                    "double[3]",
                    "position of the body origin [m], NED"
                ),
                field!(
                    PoseSample,
                    orientation_xyzw,
                    "double[4]",
                    "Hamilton quaternion [x, y, z, w] rotating body FRD vectors into NED"
                ),
            ],
        ),
        payload::<CameraFrame>(
            "CameraFrame",
            vec![
                field!(
                    CameraFrame,
                    t,
                    "double",
                    "capture (exposure) time [s] since start"
                ),
                field!(CameraFrame, index, "uint64", "frame counter since start"),
                field!(CameraFrame, width, "uint32", "width [px] (640)"),
                field!(CameraFrame, height, "uint32", "height [px] (480)"),
                field!(
                    CameraFrame,
                    pixels,
                    "uint8[307200]",
                    "8-bit gray levels, row-major, width × height bytes"
                ),
            ],
        ),
    ]
}

/// The payload type of each shared-memory service, in publication order.
fn services() -> Vec<(Topic, &'static str)> {
    vec![
        (topics::TRUTH_STATE, "StateSample"),
        (topics::ESTIMATE_STATE, "StateSample"),
        (topics::CONTROL_COMMAND, "CommandSample"),
        (topics::VISION_MARKER, "MarkerSample"),
        (topics::IMU, "ImuPayload"),
        (topics::LOOP_TIMING, "TimingSample"),
        (topics::POSE, "PoseSample"),
        (topics::CAMERA_IMAGE, "CameraFrame"),
    ]
}

fn shared_memory_page() -> String {
    let mut s = header("Shared-memory topics (iceoryx2)");
    let _ = write!(
        s,
        "While `quadd` runs, other processes may subscribe to its topics with the iceoryx2 Rust \
         crate or iceoryx2's official Python bindings of the version in `Cargo.lock` (default \
         configuration, publish–subscribe, no user header). Service names are \
         `quadd/<instance>/<topic>`: `<instance>` is `default` unless `--instance NAME` (or \
         `loop.instance`) says otherwise, and `<topic>` is the log topic without its leading \
         slash, e.g. `quadd/default/estimate/state`. The node is `quadd/<instance>`; a second \
         `quadd` with the same instance refuses to start (exit 2), and services left behind by \
         a `quadd` that died are removed at start-up.\n\n\
         Every service holds up to {} samples per subscriber and gives a new subscriber the \
         last {} (camera frames: {} and 1, overflowing to the newest). The same data, as JSON, \
         is in the log ([log-topics.md](log-topics.md)). Payloads are plain `#[repr(C)]` \
         structs without pointers, read in place from shared memory; the layouts below are \
         taken from the compiled structs (little-endian x86-64 / aarch64). `StateSample` is \
         pinned.\n\n\
         | service | payload (iceoryx2 type name) | size [bytes] |\n| --- | --- | --- |\n",
        crate::ipc::SUBSCRIBER_BUFFER,
        crate::ipc::HISTORY,
        crate::ipc::CAMERA_BUFFER,
    );
    let payloads = payloads();
    for (topic, rust) in services() {
        let Some(p) = payloads.iter().find(|p| p.rust == rust) else {
            continue;
        };
        let when = if topic == topics::TRUTH_STATE {
            " (simulation only)"
        } else if topic == topics::CAMERA_IMAGE {
            " (vision scenarios, every frame)"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "| `quadd/<instance>/{}`{when} | [`{}`](#{}) | {} |",
            topic.service_suffix(),
            p.type_name,
            anchor(p.type_name),
            p.size
        );
    }
    for p in &payloads {
        let _ = write!(
            s,
            "\n## `{}`\n\n`{}` bytes, aligned to {}.\n\n| offset | field | C type | unit and \
             meaning |\n| --- | --- | --- | --- |\n",
            p.type_name, p.size, p.align
        );
        for f in &p.fields {
            let _ = writeln!(
                s,
                "| {} | `{}` | `{}` | {} |",
                f.offset,
                f.name,
                f.c_type,
                cell(f.doc)
            );
        }
    }
    s += "\n## Subscribing from Rust\n\n```rust\nuse iceoryx2::prelude::*;\n\n\
          #[derive(Debug, Clone, Copy, ZeroCopySend)]\n#[repr(C)]\n\
          #[type_name(\"quadd::StateSample\")]\n\
          pub struct StateSample {\n    pub t: f64,\n    pub state: [f64; 12],\n}\n\n\
          let node = NodeBuilder::new().create::<ipc::Service>()?;\n\
          let name: ServiceName = \"quadd/default/estimate/state\".try_into()?;\n\
          let service = node\n    .service_builder(&name)\n    \
          .publish_subscribe::<StateSample>()\n    .open()?;\n\
          let subscriber = service.subscriber_builder().create()?;\n\
          while let Some(sample) = subscriber.receive()? {\n    \
          let s = sample.payload();\n    \
          println!(\"t = {:.3} s, altitude = {:.3} m\", s.t, -s.state[2]);\n}\n```\n\n\
          From Python, iceoryx2's bindings take a `ctypes.Structure` of the same layout \
          (`_fields_ = [(\"t\", c_double), (\"state\", c_double * 12)]`) and the same type \
          name.\n";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every leaf field of `schema` as (path, schema).
    fn leaves<'a>(
        schema: &'a serde_json::Value,
        prefix: &str,
        out: &mut Vec<(String, &'a serde_json::Value)>,
    ) {
        let Some(props) = schema.get("properties").and_then(|p| p.as_object()) else {
            return;
        };
        for (k, v) in props {
            let path = format!("{prefix}{k}");
            if v.get("properties").is_some() {
                leaves(v, &format!("{path}."), out);
            } else if let Some(items) = v.get("items").filter(|i| i.get("properties").is_some()) {
                leaves(items, &format!("{path}[]."), out);
            } else {
                out.push((path, v));
            }
        }
    }

    fn is_numeric(v: &serde_json::Value) -> bool {
        match v.get("type") {
            Some(serde_json::Value::String(t)) if t == "array" => {
                v.get("items").is_some_and(is_numeric)
            }
            Some(serde_json::Value::String(t)) => t == "number",
            Some(serde_json::Value::Array(ts)) => ts.iter().any(|t| t == "number"),
            _ => false,
        }
    }

    #[test]
    fn every_logged_field_is_described_and_every_number_has_its_unit() {
        for (topic, _, schema) in quadd_log::recorder::schemas() {
            let mut fields = Vec::new();
            leaves(&schema, "", &mut fields);
            assert!(!fields.is_empty(), "{topic}");
            for (path, v) in fields {
                let desc = v.get("description").and_then(|d| d.as_str()).unwrap_or("");
                assert!(!desc.is_empty(), "{topic} {path} has no description");
                if is_numeric(v) {
                    assert!(
                        bracketed_unit(desc).is_some(),
                        "{topic} {path}: no [unit] in {desc:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn units_come_from_the_brackets_then_the_name_then_the_type() {
        let f = toml::Value::Float(1.0);
        assert_eq!(config_unit("rate_hz", "tick rate [Hz]", &f), "Hz");
        assert_eq!(config_unit("q", "JPEG quality [1..100]", &f), "1");
        assert_eq!(config_unit("x", "a [0, 1] flag [m/s]", &f), "m/s");
        assert_eq!(config_unit("gust_peak_m_s", "peak", &f), "m/s");
        assert_eq!(config_unit("delay_s", "delay", &f), "s");
        assert_eq!(
            config_unit("on", "on/off", &toml::Value::Boolean(true)),
            "bool"
        );
        assert_eq!(
            config_unit("path", "file", &toml::Value::String(String::new())),
            "text"
        );
        assert_eq!(bracketed_unit("no unit here"), None);
        assert_eq!(bracketed_unit("quaternion x [1]"), Some("1"));
    }

    #[test]
    fn every_key_is_in_the_configuration_page_with_a_unit() {
        let page = configuration_page();
        let table = toml::Table::try_from(Config::default()).unwrap();
        for (section, key, doc) in KEYS {
            let row = page
                .lines()
                .find(|l| l.starts_with(&format!("| `{section}.{key}` |")))
                .unwrap_or_else(|| panic!("{section}.{key} missing"));
            let cells: Vec<&str> = row.split(" | ").collect();
            if let Some(v) = table[*section].get(*key) {
                assert_eq!(cells[2], cell(&config_unit(key, doc, v)), "{row}");
            } else {
                assert_eq!(cells[1], "unset", "{row}");
            }
            assert!(!cells[2].trim().is_empty(), "{row}");
        }
    }

    #[test]
    fn payload_tables_cover_each_struct_without_gaps_or_overlaps() {
        // The documented fields tile the struct: each starts where the previous one ended
        // (after padding to the next field's natural alignment) and the last ends at `size`.
        for p in payloads() {
            let mut fields: Vec<&Field> = p.fields.iter().collect();
            fields.sort_by_key(|f| f.offset);
            assert_eq!(fields[0].offset, 0, "{}", p.rust);
            let elem = |c: &str| match c.split('[').next().unwrap() {
                "double" | "uint64" => 8,
                "int32" | "uint32" => 4,
                "uint8" => 1,
                other => panic!("{other}"),
            };
            let count = |c: &str| {
                c.split_once('[').map_or(1, |(_, n)| {
                    n.trim_end_matches(']').parse::<usize>().unwrap()
                })
            };
            let mut end: usize = 0;
            for f in &fields {
                assert_eq!(
                    f.offset,
                    end.next_multiple_of(elem(f.c_type)),
                    "{}.{}",
                    p.rust,
                    f.name
                );
                end = f.offset + elem(f.c_type) * count(f.c_type);
            }
            assert_eq!(end.next_multiple_of(p.align), p.size, "{}", p.rust);
        }
    }

    #[test]
    fn every_event_kind_is_listed_once_in_the_order_of_its_documentation() {
        for (i, k) in EVENT_KINDS.iter().enumerate() {
            assert_eq!(event_doc(*k).0, i, "{}", k.name());
        }
        let page = log_topics_page();
        for k in EVENT_KINDS {
            assert!(
                page.contains(&format!("| `{}` |", k.name())),
                "{}",
                k.name()
            );
        }
    }

    #[test]
    fn every_published_service_has_its_payload_documented() {
        let documented: Vec<&str> = services().iter().map(|(t, _)| t.log).collect();
        for t in topics::PUBLISHED.iter().chain([&topics::CAMERA_IMAGE]) {
            assert!(documented.contains(&t.log), "{} has no payload row", t.log);
        }
        let page = shared_memory_page();
        for (t, rust) in services() {
            assert!(payloads().iter().any(|p| p.rust == rust), "{rust}");
            assert!(page.contains(&format!("`quadd/<instance>/{}`", t.service_suffix())));
        }
    }

    #[test]
    fn the_bash_completion_names_every_subcommand() {
        let bash = String::from_utf8(completions(ShellArg::Bash)).unwrap();
        for sub in Cli::command().get_subcommands() {
            if !sub.is_hide_set() {
                assert!(bash.contains(sub.get_name()), "{}", sub.get_name());
            }
        }
    }
}
