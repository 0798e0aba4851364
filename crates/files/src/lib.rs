//! Whole-or-nothing file writes: [`AtomicFile`] writes to a temporary name beside the target
//! (`.NAME.tmpPID` in the same folder, so the rename never crosses a file system) and renames it
//! over the target in [`AtomicFile::commit`], after `fsync`. Dropped uncommitted (an error, a
//! stop), it removes the temporary file and the target is left as it was, or absent.
//!
//! A symbolic link is written through: the file it names is replaced and the link stays a link.
//! A device or FIFO (`/dev/null`, `/dev/stdout`, a pipe) is opened and written as it is, never
//! replaced. A folder is refused.
//!
//! [`output`]: terminal output that never panics (a closed or full stdout/stderr), so a run's
//! files are never lost to a terminal.

pub mod output;

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A file being written to a temporary name beside its target (see the [crate docs](crate)).
#[derive(Debug)]
pub struct AtomicFile {
    file: File,
    /// The temporary file, until committed; `None` when writing a device directly.
    tmp: Option<PathBuf>,
    /// The file the temporary one replaces (the link's target for a symbolic link).
    target: PathBuf,
}

impl AtomicFile {
    /// Starts writing `path`: creates the temporary file beside it (or opens a device).
    pub fn create(path: &Path) -> io::Result<Self> {
        // Through a symbolic link to the file it names (the link stays a link).
        let is_link = std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
        let target = if is_link {
            std::fs::canonicalize(path)?
        } else {
            path.to_path_buf()
        };
        match std::fs::metadata(&target) {
            Ok(m) if m.is_dir() => {
                return Err(io::Error::new(
                    io::ErrorKind::IsADirectory,
                    "is a directory",
                ));
            }
            // A device or FIFO: written as it is, never replaced.
            Ok(m) if !m.is_file() => {
                let file = std::fs::OpenOptions::new().write(true).open(&target)?;
                return Ok(Self {
                    file,
                    tmp: None,
                    target,
                });
            }
            _ => {}
        }
        let name = target
            .file_name()
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
        let dir = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".tmp{}", std::process::id()));
        let tmp = dir.join(tmp_name);
        // A stale temporary file of an earlier process with our pid: ours to replace.
        let _ = std::fs::remove_file(&tmp);
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        Ok(Self {
            file,
            tmp: Some(tmp),
            target,
        })
    }

    /// The temporary file's path (`None` for a device written directly).
    pub fn temporary_path(&self) -> Option<&Path> {
        self.tmp.as_deref()
    }

    /// Finishes: flushes to disk and renames the temporary file over the target.
    pub fn commit(mut self) -> io::Result<()> {
        let Some(tmp) = self.tmp.take() else {
            return self.file.flush();
        };
        let res = self
            .file
            .sync_all()
            .and_then(|()| std::fs::rename(&tmp, &self.target));
        if res.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        res
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Writes `bytes` to `path` whole or not at all (see the [crate docs](crate)).
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "test: a panic is the failure report")]

    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("quadd-files-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn an_uncommitted_write_leaves_the_earlier_file_and_no_temporary() {
        let d = scratch("drop");
        let p = d.join("out.bin");
        std::fs::write(&p, b"earlier").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"partial").unwrap();
            assert!(f.temporary_path().unwrap().exists());
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"earlier");
        assert_eq!(names(&d), ["out.bin"]);
        write(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert_eq!(names(&d), ["out.bin"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_link_is_written_through_and_a_device_directly() {
        let d = scratch("link");
        let real = d.join("real.txt");
        std::fs::write(&real, b"old").unwrap();
        let link = d.join("link.txt");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        write(Path::new("/dev/null"), b"x").unwrap();
        assert!(write(Path::new("/dev/full"), b"x").is_err());
        assert!(write(&d, b"x").is_err());
        let _ = std::fs::remove_dir_all(&d);
    }
}
