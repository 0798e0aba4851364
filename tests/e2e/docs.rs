//! The user's reference in `docs/` stays true to the code: the generated pages equal what
//! `quadd docs` writes now, every configuration key and every logged topic and field is there
//! with its unit, `docs/python.md` names every public name of `quadrs`, and no file of the
//! repository points outside it.

use std::path::{Path, PathBuf};
use std::process::Command;

use quadd_daemon::docs::{REGENERATE, bracketed_unit};

use crate::support::{TempDir, expect_code, instance, run_in};

/// The repository's root.
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn committed_docs_match_the_code() {
    // GIVEN the pages `quadd docs` generates now
    let dir = TempDir::new("docs");
    let out = run_in(&dir.0, &["docs", "--out", "gen"]);
    expect_code(&out, 0);
    let mut generated: Vec<_> = std::fs::read_dir(dir.path("gen"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    generated.sort();
    assert_eq!(
        generated,
        [
            "cli.md",
            "configuration.md",
            "log-topics.md",
            "shared-memory.md",
            "summary.md"
        ]
    );
    // THEN each equals the committed page.
    let mut stale = Vec::new();
    for name in &generated {
        let committed = std::fs::read_to_string(root().join("docs").join(name)).unwrap_or_default();
        if committed != read(&dir.path("gen").join(name)) {
            stale.push(format!("docs/{name}"));
        }
    }
    assert!(
        stale.is_empty(),
        "{} out of date with the code: run `{REGENERATE}` in the repository and commit the result",
        stale.join(", ")
    );
}

#[test]
fn every_key_of_print_config_is_documented_with_its_unit() {
    let dir = TempDir::new("docs-cfg");
    let out = run_in(&dir.0, &["--print-config"]);
    expect_code(&out, 0);
    let toml = String::from_utf8(out.stdout).unwrap();
    let page = read(&root().join("docs/configuration.md"));
    let (mut section, mut comment, mut keys) = (String::new(), String::new(), 0);
    for line in toml.lines() {
        if let Some(s) = line.strip_prefix('[') {
            section = s.trim_end_matches(']').to_string();
        } else if let Some(c) = line.strip_prefix("# ") {
            comment = c.to_string();
        } else if let Some((key, _)) = line.split_once(" = ") {
            keys += 1;
            let row = page
                .lines()
                .find(|l| l.starts_with(&format!("| `{section}.{key}` |")))
                .unwrap_or_else(|| panic!("docs/configuration.md lacks {section}.{key}"));
            let unit = row.split(" | ").nth(2).unwrap_or_default().trim();
            assert!(!unit.is_empty(), "{section}.{key}: no unit in {row}");
            if let Some(u) = bracketed_unit(&comment) {
                assert_eq!(unit, u, "{section}.{key}: documented as {comment:?}");
            }
        }
    }
    assert!(keys > 50, "{keys} keys");
}

/// Leaf fields of a JSON Schema: (dotted path, description).
fn leaves(schema: &serde_json::Value, prefix: &str, out: &mut Vec<(String, String)>) {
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
            let d = v.get("description").and_then(|d| d.as_str()).unwrap_or("");
            out.push((path, d.to_string()));
        }
    }
}

/// The section of `page` under the heading `` ## `topic` `` (up to the next heading), following a
/// "the same as [`other`]" reference.
fn section<'a>(page: &'a str, topic: &str) -> &'a str {
    let head = format!("\n## `{topic}`\n");
    let start = page
        .find(&head)
        .unwrap_or_else(|| panic!("docs/log-topics.md has no section for {topic}"))
        + head.len();
    let rest = &page[start..];
    let body = &rest[..rest.find("\n## ").unwrap_or(rest.len())];
    if let Some(i) = body.find("the same as [`") {
        let other = &body[i + "the same as [`".len()..];
        return section(page, &other[..other.find('`').unwrap()]);
    }
    body
}

#[test]
fn every_topic_and_field_a_run_logs_is_documented_with_its_unit() {
    // GIVEN the log of a short vision landing (it writes every topic, images included)
    let dir = TempDir::new("docs-log");
    let out = run_in(
        &dir.0,
        &[
            "--sim",
            "--scenario",
            "landing",
            "--duration",
            "1",
            "--log",
            "l.mcap",
            "--instance",
            &instance("docs"),
        ],
    );
    assert!(matches!(out.status.code(), Some(0 | 1)), "{out:?}");
    let bytes = std::fs::read(dir.path("l.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let page = read(&root().join("docs/log-topics.md"));
    let mut topics = 0;
    // THEN every channel has its section, and every field of the schema in the file has its
    // row there with the unit its description gives.
    for ch in summary.channels.values() {
        topics += 1;
        let body = section(&page, &ch.topic);
        let schema: serde_json::Value =
            serde_json::from_slice(&ch.schema.as_ref().unwrap().data).unwrap();
        let mut fields = Vec::new();
        leaves(&schema, "", &mut fields);
        for (field, desc) in fields {
            let row = body
                .lines()
                .find(|l| l.starts_with(&format!("| `{field}` |")))
                .unwrap_or_else(|| panic!("{}: field {field} undocumented", ch.topic));
            if let Some(unit) = bracketed_unit(&desc) {
                assert!(row.contains(&format!("[{unit}]")), "{}: {row}", ch.topic);
            }
        }
    }
    assert_eq!(topics, 11);
    for t in [
        "/truth/state",
        "/camera/image",
        "/vision/detection",
        "/baro",
    ] {
        assert!(summary.channels.values().any(|c| c.topic == t), "{t}");
    }
}

#[test]
fn python_md_names_every_public_name_of_quadrs() {
    let init = read(&root().join("py/python/quadrs/__init__.py"));
    let all = &init[init.find("__all__ = [").unwrap()..];
    let all = &all[..all.find(']').unwrap()];
    let names: Vec<&str> = all.split('"').skip(1).step_by(2).collect();
    assert!(names.len() > 20, "{names:?}");
    let page = read(&root().join("docs/python.md"));
    let is_ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    for n in names {
        let as_word = page.match_indices(n).any(|(i, _)| {
            !page[..i].chars().next_back().is_some_and(is_ident)
                && !page[i + n.len()..].chars().next().is_some_and(is_ident)
        });
        assert!(as_word, "docs/python.md does not name {n}");
    }
}

/// The repository's files (tracked or not ignored), relative to the root.
fn repository_files() -> Vec<PathBuf> {
    let out = Command::new("git")
        .args(["ls-files", "--cached", "--others", "--exclude-standard"])
        .current_dir(root())
        .output()
        .expect("git is needed to list the repository's files");
    assert!(out.status.success(), "{out:?}");
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(PathBuf::from)
        .filter(|p| root().join(p).is_file())
        .collect()
}

/// Whether `target` (a path written in `file`) names a file inside the repository: relative to
/// the file's folder, to the root, or to `docs/` (the pages name each other by file name).
fn resolves(file: &Path, target: &str) -> bool {
    let root = root();
    let dir = root.join(file).parent().unwrap().to_path_buf();
    [
        dir.join(target),
        root.join(target),
        root.join("docs").join(target),
    ]
    .iter()
    .any(|p| {
        p.canonicalize()
            .is_ok_and(|c| c.starts_with(&root) && c.exists())
    })
}

#[test]
fn no_file_refers_outside_the_repository() {
    // Spelled in pieces so this file does not match itself.
    let forbidden = [
        concat!("..", "/shared"),
        concat!("shared", "/paper"),
        concat!("DESIGN", ".md"),
        concat!("NOTES", ".md"),
        concat!("STYLE", ".md"),
        concat!("/work", "/"),
    ];
    let mut bad = Vec::new();
    let mut checked = 0;
    for file in repository_files() {
        let ext = file.extension().and_then(|e| e.to_str()).unwrap_or("");
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !matches!(ext, "md" | "rs" | "py" | "pyi" | "toml" | "sh") && name != "Makefile" {
            continue;
        }
        checked += 1;
        let text = read(&root().join(&file));
        for (n, line) in text.lines().enumerate() {
            for f in forbidden {
                if line.contains(f) {
                    bad.push(format!("{}:{}: {f}", file.display(), n + 1));
                }
            }
            // Every `*.md` path written anywhere names a file of the repository.
            let mut rest = line;
            while let Some(i) = rest.find(".md") {
                let before = &rest[..i];
                let start = before
                    .rfind(|c: char| !(c.is_ascii_alphanumeric() || "_-./".contains(c)))
                    .map_or(0, |j| j + 1);
                let path = &rest[start..i + 3];
                let is_word_end = !rest[i + 3..]
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_ascii_alphanumeric());
                if path.len() > 3 && is_word_end && !resolves(&file, path) {
                    bad.push(format!("{}:{}: {path}", file.display(), n + 1));
                }
                rest = &rest[i + 3..];
            }
            // Markdown links point into the repository (or to the web).
            if ext == "md" {
                let mut rest = line;
                while let Some(i) = rest.find("](") {
                    let after = &rest[i + 2..];
                    let end = after.find(')').unwrap_or(after.len());
                    let target = after[..end].split('#').next().unwrap_or("");
                    let external = target.contains("://") || target.starts_with("mailto:");
                    if !target.is_empty() && !external && !resolves(&file, target) {
                        bad.push(format!("{}:{}: link {target}", file.display(), n + 1));
                    }
                    rest = &after[end..];
                }
            }
        }
    }
    assert!(checked > 50, "{checked} files");
    assert!(
        bad.is_empty(),
        "references outside the repository:\n{}",
        bad.join("\n")
    );
}
