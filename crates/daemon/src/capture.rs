//! The capture process: `quadd-capture` (src/capture_main.rs) opens the camera with OpenCV's
//! `videoio` and hands 8-bit gray frames to quadd over a pipe; [`CaptureProcess`] is quadd's
//! side of it, used by the capture thread of [`crate::camera`].
//!
//! # Why a process
//!
//! `videoio` links FFmpeg, GStreamer and their dependencies (with `imgcodecs`, about 220 shared
//! libraries): loading them took 0.1–0.3 s at every start of `quadd`, whatever the command
//! (issue 27). Only `--hardware --camera` and `quadd check --camera` need them, so only the
//! capture process links them; `quadd-main` loads 27 (counted as `ldd` lists them). The process boundary also
//! contains a driver or demuxer that hangs or crashes: quadd kills the process and carries on
//! (the camera counts as stopped).
//!
//! # Protocol
//!
//! `quadd-capture KIND PATH WIDTH HEIGHT` (`KIND` = `device`, `file` or `stream`; `WIDTH` ×
//! `HEIGHT` the calibrated frame size a device is asked for) writes records to its standard
//! output, little-endian:
//!
//! | record | tag | fields |
//! | --- | --- | --- |
//! | opened | `O` | backend name (u16 length + UTF-8), the source's frame rate [Hz] (f64, 0 when it states none), its frame count (f64, 0 when unknown) |
//! | refused | `E` | stage (u8: `o` open, `f` first frame), reason (u32 length + UTF-8) |
//! | frame | `F` | grab time (u64, `CLOCK_MONOTONIC` [ns] read right after `grab()` returned: the same clock as quadd's), position in a file [ms] (f64, NaN for devices and streams), width, height (u32 each), width × height gray bytes |
//! | failed grab | `X` | grab time (u64 [ns]), reason (u32 length + UTF-8) |
//!
//! After `O` the first frame follows at once (a refusal ends the process instead). Then each
//! byte `g` quadd writes to the process's standard input asks for one grab, answered by one
//! `F` or `X`: quadd decides when a grab happens (a file is paced by quadd's clock, as before).
//! End of its standard input, or the death of quadd (`PR_SET_PDEATHSIG`), ends the process.
//! It runs in its own process group, so a Ctrl-C at the terminal reaches quadd only, which
//! lands and then stops the camera itself.

use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

/// The capture program's file name; it is installed beside `quadd-main`.
pub const CAPTURE_PROGRAM: &str = "quadd-capture";
/// The byte that asks the capture process for one grab.
pub const REQUEST_GRAB: u8 = b'g';
/// The largest frame the protocol carries [px per side].
pub const MAX_SIDE_PX: u32 = 16_384;
/// The longest text field the protocol carries [B].
const MAX_TEXT: usize = 64 * 1024;

/// What kind of source the capture process opens (the `KIND` argument).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// A V4L2 device (`CAP_V4L2`).
    Device,
    /// A video file (FFmpeg, then any backend), played at quadd's pace.
    File,
    /// A network stream (FFmpeg with open and read timeouts, then any backend).
    Stream,
}

impl SourceKind {
    /// The argument spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Device => "device",
            Self::File => "file",
            Self::Stream => "stream",
        }
    }

    /// Parses the argument spelling.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "device" => Some(Self::Device),
            "file" => Some(Self::File),
            "stream" => Some(Self::Stream),
            _ => None,
        }
    }
}

/// The `O` record: what was opened.
#[derive(Debug, Clone, PartialEq)]
pub struct Opened {
    /// OpenCV backend name (`V4L2`, `FFMPEG`, ...).
    pub backend: String,
    /// The source's frame rate [Hz] (`CAP_PROP_FPS`; 0 when it states none).
    pub rate_hz: f64,
    /// Frames in a file (`CAP_PROP_FRAME_COUNT`; 0 when unknown).
    pub frame_count: f64,
}

/// The stage an `E` record refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The source could not be opened.
    Open,
    /// It opened but delivered no usable first frame.
    FirstFrame,
}

/// One record from the capture process (the pixels of a frame go to the caller's buffer).
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// `O`.
    Opened(Opened),
    /// `E`.
    Refused(Refusal, String),
    /// `F`: a gray frame of `width` × `height` bytes, now in the buffer.
    Frame {
        /// `CLOCK_MONOTONIC` after the grab [ns].
        grab_ns: u64,
        /// Position in a file [ms] (NaN for devices and streams).
        pos_ms: f64,
        /// Width [px].
        width: u32,
        /// Height [px].
        height: u32,
    },
    /// `X`.
    GrabFailed {
        /// `CLOCK_MONOTONIC` after the failed grab [ns].
        grab_ns: u64,
        /// What failed.
        reason: String,
    },
}

fn put_text(w: &mut impl Write, len_bytes: usize, s: &str) -> io::Result<()> {
    let b = &s.as_bytes()[..s.len().min(MAX_TEXT)];
    if len_bytes == 2 {
        w.write_all(&(b.len() as u16).to_le_bytes())?;
    } else {
        w.write_all(&(b.len() as u32).to_le_bytes())?;
    }
    w.write_all(b)
}

/// Writes an `O` record.
pub fn write_opened(w: &mut impl Write, o: &Opened) -> io::Result<()> {
    w.write_all(b"O")?;
    put_text(w, 2, &o.backend)?;
    w.write_all(&o.rate_hz.to_le_bytes())?;
    w.write_all(&o.frame_count.to_le_bytes())
}

/// Writes an `E` record.
pub fn write_refused(w: &mut impl Write, stage: Refusal, reason: &str) -> io::Result<()> {
    w.write_all(b"E")?;
    w.write_all(match stage {
        Refusal::Open => b"o",
        Refusal::FirstFrame => b"f",
    })?;
    put_text(w, 4, reason)
}

/// Writes an `F` record of the gray frame `pixels` (`width` × `height` bytes).
pub fn write_frame(
    w: &mut impl Write,
    grab_ns: u64,
    pos_ms: f64,
    width: u32,
    height: u32,
    pixels: &[u8],
) -> io::Result<()> {
    if pixels.len() as u64 != u64::from(width) * u64::from(height)
        || width > MAX_SIDE_PX
        || height > MAX_SIDE_PX
    {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("a {width}x{height} frame with {} bytes", pixels.len()),
        ));
    }
    w.write_all(b"F")?;
    w.write_all(&grab_ns.to_le_bytes())?;
    w.write_all(&pos_ms.to_le_bytes())?;
    w.write_all(&width.to_le_bytes())?;
    w.write_all(&height.to_le_bytes())?;
    w.write_all(pixels)
}

/// Writes an `X` record.
pub fn write_grab_failed(w: &mut impl Write, grab_ns: u64, reason: &str) -> io::Result<()> {
    w.write_all(b"X")?;
    w.write_all(&grab_ns.to_le_bytes())?;
    put_text(w, 4, reason)
}

fn bad(what: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, what)
}

fn get<const N: usize>(r: &mut impl Read) -> io::Result<[u8; N]> {
    let mut b = [0u8; N];
    r.read_exact(&mut b)?;
    Ok(b)
}

fn get_text(r: &mut impl Read, len_bytes: usize) -> io::Result<String> {
    let n = if len_bytes == 2 {
        usize::from(u16::from_le_bytes(get(r)?))
    } else {
        u32::from_le_bytes(get(r)?) as usize
    };
    if n > MAX_TEXT {
        return Err(bad(format!("a text field of {n} bytes")));
    }
    let mut b = vec![0u8; n];
    r.read_exact(&mut b)?;
    Ok(String::from_utf8_lossy(&b).into_owned())
}

/// Reads one record; a frame's pixels go into `pixels` (resized to fit, reused). Garbage (an
/// unknown tag, an oversized field) is an `InvalidData` error, a closed pipe `UnexpectedEof`.
pub fn read_record(r: &mut impl Read, pixels: &mut Vec<u8>) -> io::Result<Record> {
    let [tag] = get::<1>(r)?;
    match tag {
        b'O' => {
            let backend = get_text(r, 2)?;
            let rate_hz = f64::from_le_bytes(get(r)?);
            let frame_count = f64::from_le_bytes(get(r)?);
            Ok(Record::Opened(Opened {
                backend,
                rate_hz,
                frame_count,
            }))
        }
        b'E' => {
            let stage = match get::<1>(r)? {
                [b'o'] => Refusal::Open,
                [b'f'] => Refusal::FirstFrame,
                [s] => return Err(bad(format!("refusal stage {s}"))),
            };
            Ok(Record::Refused(stage, get_text(r, 4)?))
        }
        b'F' => {
            let grab_ns = u64::from_le_bytes(get(r)?);
            let pos_ms = f64::from_le_bytes(get(r)?);
            let width = u32::from_le_bytes(get(r)?);
            let height = u32::from_le_bytes(get(r)?);
            if width > MAX_SIDE_PX || height > MAX_SIDE_PX {
                return Err(bad(format!("a {width}x{height} frame")));
            }
            pixels.resize(width as usize * height as usize, 0);
            r.read_exact(pixels)?;
            Ok(Record::Frame {
                grab_ns,
                pos_ms,
                width,
                height,
            })
        }
        b'X' => {
            let grab_ns = u64::from_le_bytes(get(r)?);
            Ok(Record::GrabFailed {
                grab_ns,
                reason: get_text(r, 4)?,
            })
        }
        t => Err(bad(format!("unknown record tag 0x{t:02x}"))),
    }
}

/// The capture program beside the running executable.
pub fn default_program() -> io::Result<PathBuf> {
    Ok(std::env::current_exe()?.with_file_name(CAPTURE_PROGRAM))
}

/// What [`CaptureProcess::spawn`] reports when the source could not be used.
#[derive(Debug, Clone, PartialEq)]
pub enum SpawnError {
    /// The program could not be started (missing, not executable).
    Start(String),
    /// The process refused the source.
    Refused(Refusal, String),
    /// The process ended or broke the protocol before its first frame.
    Broken(String),
}

/// A running capture process.
#[derive(Debug)]
pub struct CaptureProcess {
    child: Child,
    stdin: BufWriter<ChildStdin>,
    stdout: BufReader<ChildStdout>,
}

/// One answer to [`CaptureProcess::grab`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Grab {
    /// A frame of `width` × `height` gray bytes, in the caller's buffer.
    Frame {
        /// `CLOCK_MONOTONIC` after the grab [ns].
        grab_ns: u64,
        /// Position in a file [ms] (NaN otherwise).
        pos_ms: f64,
        /// Width [px].
        width: u32,
        /// Height [px].
        height: u32,
    },
    /// The grab failed at `grab_ns` (end of a file, a timeout, a device error).
    Failed {
        /// `CLOCK_MONOTONIC` after the failed grab [ns].
        grab_ns: u64,
    },
}

impl Grab {
    /// `CLOCK_MONOTONIC` after the grab, whether it delivered a frame or not [ns].
    pub fn grab_ns(&self) -> u64 {
        match *self {
            Self::Frame { grab_ns, .. } | Self::Failed { grab_ns } => grab_ns,
        }
    }
}

impl CaptureProcess {
    /// Starts `program` on `path` and waits for its `O` record and first frame (into `pixels`).
    /// Blocks until the process answers, so call it on the capture thread: `on_spawn` receives
    /// the process id as soon as it exists, for another thread to end a wait that lasts too
    /// long by killing the process.
    pub fn spawn(
        program: &Path,
        kind: SourceKind,
        path: &str,
        size: (i32, i32),
        pixels: &mut Vec<u8>,
        on_spawn: impl FnOnce(u32),
    ) -> Result<(Self, Opened, Grab), SpawnError> {
        use std::os::unix::process::CommandExt as _;
        let mut child = Command::new(program)
            .args([
                kind.as_str(),
                path,
                &size.0.to_string(),
                &size.1.to_string(),
            ])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .map_err(|e| SpawnError::Start(format!("{}: {e}", program.display())))?;
        on_spawn(child.id());
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(SpawnError::Start("no pipes to the capture process".into()));
        };
        let mut p = Self {
            child,
            stdin: BufWriter::new(stdin),
            stdout: BufReader::with_capacity(1 << 20, stdout),
        };
        let opened = match read_record(&mut p.stdout, pixels) {
            Ok(Record::Opened(o)) => o,
            Ok(Record::Refused(stage, reason)) => return Err(SpawnError::Refused(stage, reason)),
            Ok(other) => return Err(SpawnError::Broken(format!("{other:?} before opening"))),
            Err(e) => return Err(SpawnError::Broken(p.ended(&e))),
        };
        let first = match read_record(&mut p.stdout, pixels) {
            Ok(Record::Frame {
                grab_ns,
                pos_ms,
                width,
                height,
            }) => Grab::Frame {
                grab_ns,
                pos_ms,
                width,
                height,
            },
            Ok(Record::Refused(stage, reason)) => return Err(SpawnError::Refused(stage, reason)),
            Ok(other) => return Err(SpawnError::Broken(format!("{other:?} as first frame"))),
            Err(e) => return Err(SpawnError::Broken(p.ended(&e))),
        };
        Ok((p, opened, first))
    }

    /// The process id.
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Asks for one grab and waits for it; a frame's pixels go into `pixels`. An error means
    /// the process is gone or broke the protocol (its text says which, with the exit status).
    pub fn grab(&mut self, pixels: &mut Vec<u8>) -> Result<Grab, String> {
        let sent = self
            .stdin
            .write_all(&[REQUEST_GRAB])
            .and_then(|()| self.stdin.flush());
        if let Err(e) = sent {
            return Err(self.ended(&e));
        }
        match read_record(&mut self.stdout, pixels) {
            Ok(Record::Frame {
                grab_ns,
                pos_ms,
                width,
                height,
            }) => Ok(Grab::Frame {
                grab_ns,
                pos_ms,
                width,
                height,
            }),
            Ok(Record::GrabFailed { grab_ns, .. }) => Ok(Grab::Failed { grab_ns }),
            Ok(other) => {
                let _ = self.child.kill();
                Err(format!(
                    "the capture process broke the protocol ({other:?})"
                ))
            }
            Err(e) => Err(self.ended(&e)),
        }
    }

    /// Describes a broken pipe: the process's exit status when it has ended, else the error
    /// (and the process is killed: it no longer speaks the protocol).
    fn ended(&mut self, e: &io::Error) -> String {
        if e.kind() != io::ErrorKind::UnexpectedEof && e.kind() != io::ErrorKind::BrokenPipe {
            let _ = self.child.kill();
            let _ = self.child.wait();
            return format!("the capture process broke the protocol ({e})");
        }
        match self.child.wait() {
            Ok(status) => format!("the capture process ended ({status})"),
            Err(w) => format!("the capture process ended ({e}; {w})"),
        }
    }
}

impl Drop for CaptureProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_garbage_is_an_error_not_a_panic() {
        let mut buf = Vec::new();
        let o = Opened {
            backend: "FFMPEG".into(),
            rate_hz: 29.97,
            frame_count: 300.0,
        };
        write_opened(&mut buf, &o).unwrap();
        let px: Vec<u8> = (0..12).collect();
        write_frame(&mut buf, 123, 33.3, 4, 3, &px).unwrap();
        write_grab_failed(&mut buf, 456, "end of file").unwrap();
        write_refused(&mut buf, Refusal::FirstFrame, "no frame").unwrap();
        let mut r = buf.as_slice();
        let mut pixels = Vec::new();
        assert_eq!(read_record(&mut r, &mut pixels).unwrap(), Record::Opened(o));
        assert_eq!(
            read_record(&mut r, &mut pixels).unwrap(),
            Record::Frame {
                grab_ns: 123,
                pos_ms: 33.3,
                width: 4,
                height: 3
            }
        );
        assert_eq!(pixels, px);
        assert_eq!(
            read_record(&mut r, &mut pixels).unwrap(),
            Record::GrabFailed {
                grab_ns: 456,
                reason: "end of file".into()
            }
        );
        assert_eq!(
            read_record(&mut r, &mut pixels).unwrap(),
            Record::Refused(Refusal::FirstFrame, "no frame".into())
        );
        let eof = read_record(&mut r, &mut pixels).unwrap_err();
        assert_eq!(eof.kind(), io::ErrorKind::UnexpectedEof);
        // An unknown tag, an oversized frame, a truncated frame, a huge text length.
        let mut huge = b"F".to_vec();
        huge.extend_from_slice(&[0; 16]);
        huge.extend_from_slice(&100_000u32.to_le_bytes());
        huge.extend_from_slice(&1u32.to_le_bytes());
        let mut text = b"X".to_vec();
        text.extend_from_slice(&[0; 8]);
        text.extend_from_slice(&u32::MAX.to_le_bytes());
        for (garbage, kind) in [
            (b"Z".to_vec(), io::ErrorKind::InvalidData),
            (huge, io::ErrorKind::InvalidData),
            (buf[..buf.len() / 2].to_vec(), io::ErrorKind::UnexpectedEof),
            (text, io::ErrorKind::InvalidData),
        ] {
            let mut r = garbage.as_slice();
            let mut last = Ok(Record::GrabFailed {
                grab_ns: 0,
                reason: String::new(),
            });
            while last.is_ok() {
                last = read_record(&mut r, &mut pixels);
            }
            assert_eq!(last.unwrap_err().kind(), kind);
        }
        assert!(write_frame(&mut Vec::new(), 0, 0.0, 4, 4, &px).is_err());
    }

    #[test]
    fn a_missing_program_is_a_start_error_naming_it() {
        let mut px = Vec::new();
        let e = CaptureProcess::spawn(
            Path::new("/nonexistent/quadd-capture"),
            SourceKind::File,
            "/x.avi",
            (640, 480),
            &mut px,
            |_| {},
        )
        .unwrap_err();
        assert!(
            matches!(&e, SpawnError::Start(m) if m.contains("/nonexistent/quadd-capture")),
            "{e:?}"
        );
    }

    #[test]
    fn a_program_that_breaks_the_protocol_is_reported_with_its_exit_status() {
        // `sh -c 'echo garbage; exit 3'` stands in for a capture process gone wrong.
        let dir = std::env::temp_dir().join(format!("quadd-capture-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let prog = dir.join("fake-capture");
        std::fs::write(&prog, "#!/bin/sh\nexit 3\n").unwrap();
        {
            use std::os::unix::fs::PermissionsExt as _;
            std::fs::set_permissions(&prog, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        let mut px = Vec::new();
        let e = CaptureProcess::spawn(&prog, SourceKind::File, "/x", (4, 4), &mut px, |_| {})
            .unwrap_err();
        assert!(
            matches!(&e, SpawnError::Broken(m) if m.contains("exit status: 3")),
            "{e:?}"
        );
        std::fs::write(&prog, "#!/bin/sh\nprintf 'Zgarbage'\nsleep 30\n").unwrap();
        let e = CaptureProcess::spawn(&prog, SourceKind::File, "/x", (4, 4), &mut px, |_| {})
            .unwrap_err();
        assert!(
            matches!(&e, SpawnError::Broken(m) if m.contains("unknown record tag 0x5a")),
            "{e:?}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
