//! The files of one invocation, checked before anything runs: no output may be another output
//! or an input (`--log X --summary X`, `--log cfg.toml --config cfg.toml`), a log is never
//! written over an existing file that is not MCAP, and every output's folder exists and is
//! writable. All of these are exit 2 (bad arguments), found at start-up instead of after the run.
//!
//! Two paths name the same file when they resolve to the same inode (existing files: hard links,
//! symlinks, `./x` and `x` alike) or, for files not yet created, to the same canonical folder and
//! file name.

use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};

use crate::CommandError;

/// The first bytes of every MCAP file (MCAP spec, "Magic").
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// What a path is for, in messages (`--log`, `--summary`, `--config`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Read only.
    Input,
    /// Written by this run.
    Output,
    /// The MCAP log: an output that may only replace an MCAP file (or an empty one).
    Log,
}

/// One named path of an invocation.
#[derive(Debug, Clone)]
pub struct NamedPath<'a> {
    /// The option that gave it (`--summary`, `log.path`, ...).
    pub option: &'a str,
    /// The path.
    pub path: &'a Path,
    /// Input, output or log.
    pub role: Role,
}

/// The identity of a path: (device, inode) when it exists, else its canonical folder + name.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Identity {
    Inode(u64, u64),
    Planned(PathBuf),
}

fn identity(path: &Path) -> Identity {
    if let Ok(m) = std::fs::metadata(path) {
        return Identity::Inode(m.dev(), m.ino());
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let folder = std::fs::canonicalize(parent).unwrap_or_else(|_| parent.to_path_buf());
    Identity::Planned(match path.file_name() {
        Some(name) => folder.join(name),
        None => folder,
    })
}

/// Checks the paths of one invocation (see the [module docs](self)).
pub fn check(paths: &[NamedPath<'_>]) -> Result<(), CommandError> {
    for (i, a) in paths.iter().enumerate() {
        for b in &paths[i + 1..] {
            if a.role == Role::Input && b.role == Role::Input {
                continue;
            }
            if identity(a.path) == identity(b.path) {
                return Err(CommandError::Usage(format!(
                    "{} {} and {} {} are the same file: {}",
                    a.option,
                    a.path.display(),
                    b.option,
                    b.path.display(),
                    if a.role == Role::Input || b.role == Role::Input {
                        "an output would overwrite an input"
                    } else {
                        "one output would overwrite the other"
                    }
                )));
            }
        }
    }
    for p in paths.iter().filter(|p| p.role != Role::Input) {
        check_output(p)?;
    }
    Ok(())
}

/// An input must be a regular file: a device (`/dev/zero`), FIFO or folder would be read
/// forever, block or fail late (exit 2, at once, before any output is touched).
pub fn check_regular_input(option: &str, path: &Path) -> Result<(), CommandError> {
    let refuse = |why: String| CommandError::Usage(format!("{option} {}: {why}", path.display()));
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(m) if m.is_dir() => Err(refuse("is a directory, not a file".into())),
        Ok(_) => Err(refuse(
            "not a regular file (a device, FIFO or socket); give a log file".into(),
        )),
        Err(e) => Err(refuse(e.to_string())),
    }
}

/// The checks of a one-input, one-output command (`report`, `convert`): the input is a regular
/// file, the output is not the input however spelled, and the output can be created.
pub fn check_input_output(
    input: &Path,
    output_option: &str,
    output: &Path,
) -> Result<(), CommandError> {
    check_regular_input("input", input)?;
    check(&[
        NamedPath {
            option: "input",
            path: input,
            role: Role::Input,
        },
        NamedPath {
            option: output_option,
            path: output,
            role: Role::Output,
        },
    ])
}

/// A failure writing the output `path`: exit 1 for a file (the disk filled up, the run went
/// wrong), exit 2 for a device or FIFO that refuses the bytes (`-o /dev/full`: the argument is
/// wrong).
pub fn output_error(path: &Path, source: std::io::Error) -> CommandError {
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
        CommandError::Usage(format!(
            "-o {}: cannot be written ({source}); give a file",
            path.display()
        ))
    } else {
        CommandError::Io {
            what: format!("writing {}", path.display()),
            source,
        }
    }
}

/// An output must be creatable: its folder exists and is writable, it is not a folder, and a
/// log replaces only an MCAP file (a finished or cut-short log), an empty file or a device.
fn check_output(p: &NamedPath<'_>) -> Result<(), CommandError> {
    let shown = p.path.display();
    let refuse = |why: String| CommandError::Usage(format!("{} {shown}: {why}", p.option));
    match std::fs::metadata(p.path) {
        Ok(m) if m.is_dir() => return Err(refuse("is a directory".into())),
        Ok(m) if m.is_file() => {
            if !writable(p.path) {
                return Err(refuse("not writable (permission denied)".into()));
            }
            if p.role == Role::Log && m.len() > 0 && !starts_with_mcap_magic(p.path) {
                return Err(refuse(
                    "exists and is not an MCAP file; refusing to write a log over it \
                     (remove it or choose another --log)"
                        .into(),
                ));
            }
        }
        // A device (/dev/null, /dev/full) or FIFO: written as it is.
        Ok(_) => {}
        // Not there yet (or a path through a file, ENOTDIR): judge by its folder.
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
            ) =>
        {
            let parent = match p.path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            match std::fs::metadata(parent) {
                Ok(m) if m.is_dir() => {
                    if !writable(parent) {
                        return Err(refuse(format!(
                            "folder {} is not writable (permission denied)",
                            parent.display()
                        )));
                    }
                }
                Ok(_) => return Err(refuse(format!("{} is not a folder", parent.display()))),
                Err(e) => return Err(refuse(format!("folder {}: {e}", parent.display()))),
            }
        }
        Err(e) => return Err(refuse(e.to_string())),
    }
    Ok(())
}

/// `access(path, W_OK)`: whether this process may write `path`.
fn writable(path: &Path) -> bool {
    use std::os::unix::ffi::OsStrExt as _;
    let Ok(c) = std::ffi::CString::new(path.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: `c` is a valid NUL-terminated string for the duration of the call.
    unsafe { libc::access(c.as_ptr(), libc::W_OK) == 0 }
}

fn starts_with_mcap_magic(path: &Path) -> bool {
    use std::io::Read as _;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| &head == MCAP_MAGIC)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadd-paths-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn out<'a>(option: &'a str, path: &'a Path) -> NamedPath<'a> {
        NamedPath {
            option,
            path,
            role: Role::Output,
        }
    }

    fn log(path: &Path) -> NamedPath<'_> {
        NamedPath {
            option: "--log",
            path,
            role: Role::Log,
        }
    }

    fn input<'a>(option: &'a str, path: &'a Path) -> NamedPath<'a> {
        NamedPath {
            option,
            path,
            role: Role::Input,
        }
    }

    #[test]
    fn the_same_file_under_two_names_is_refused() {
        let d = scratch("same");
        let cfg = d.join("cfg.toml");
        std::fs::write(&cfg, "").unwrap();
        let link = d.join("link.toml");
        std::os::unix::fs::symlink(&cfg, &link).unwrap();
        let dotted = d.join(".").join("cfg.toml");
        let planned = d.join("new.json");
        let planned_dotted = d.join("sub/../new.json");
        std::fs::create_dir_all(d.join("sub")).unwrap();
        for pair in [
            [log(&planned), out("--summary", &planned)],
            [log(&planned), out("--summary", &planned_dotted)],
            [input("--config", &cfg), log(&cfg)],
            [input("--config", &cfg), out("--summary", &link)],
            [input("--config", &dotted), log(&cfg)],
        ] {
            let e = check(&pair).unwrap_err();
            assert!(e.to_string().contains("are the same file"), "{e}");
            assert_eq!(e.exit_code(), 2);
        }
        // Two different outputs and two equal inputs are fine.
        check(&[log(&d.join("a.mcap")), out("--summary", &planned)]).unwrap();
        check(&[input("--config", &cfg), input("calibration", &link)]).unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_log_only_replaces_an_mcap_or_empty_file() {
        let d = scratch("overwrite");
        let text = d.join("notes.txt");
        std::fs::write(&text, "precious").unwrap();
        let e = check(&[log(&text)]).unwrap_err();
        assert!(e.to_string().contains("not an MCAP file"), "{e}");
        assert_eq!(std::fs::read(&text).unwrap(), b"precious");
        // The same file as a summary (not a log) may be replaced.
        check(&[out("--summary", &text)]).unwrap();
        let old = d.join("old.mcap");
        std::fs::write(&old, [&MCAP_MAGIC[..], b"cut short"].concat()).unwrap();
        check(&[log(&old)]).unwrap();
        let empty = d.join("empty.mcap");
        std::fs::write(&empty, "").unwrap();
        check(&[log(&empty)]).unwrap();
        check(&[log(Path::new("/dev/null"))]).unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn outputs_in_missing_folders_or_on_folders_are_refused() {
        let d = scratch("folders");
        for (p, why) in [
            (d.join("missing/x.mcap"), "No such file"),
            (d.clone(), "is a directory"),
            (d.join("f/x.json"), "is not a folder"),
        ] {
            std::fs::write(d.join("f"), "").unwrap();
            let e = check(&[out("--summary", &p)]).unwrap_err();
            assert!(e.to_string().contains(why), "{p:?}: {e}");
            assert_eq!(e.exit_code(), 2);
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}
