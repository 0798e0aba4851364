//! `quadd-capture`: the camera process of `quadd --hardware --camera` and `quadd check
//! --camera` (see [`quadd_daemon::capture`] for why it is a process and for its protocol).
//! It opens the source with OpenCV's `videoio` — V4L2 for devices; FFmpeg, then any backend,
//! for files and streams (streams with [`STREAM_OPEN_TIMEOUT_MS`] and
//! [`STREAM_READ_TIMEOUT_MS`]) — converts each frame to 8-bit gray and writes it to its
//! standard output when quadd asks for one. Not meant to be run by hand.

use std::io::{self, BufWriter, Read as _, Write as _};
use std::process::ExitCode;

use opencv::core::{self as cvcore, Mat};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use quadd_daemon::camera::{STREAM_OPEN_TIMEOUT_MS, STREAM_READ_TIMEOUT_MS};
use quadd_daemon::capture::{
    Opened, REQUEST_GRAB, Refusal, SourceKind, write_frame, write_grab_failed, write_opened,
    write_refused,
};
use quadd_daemon::clock::monotonic_ns;

fn cv_msg(e: &opencv::Error) -> String {
    e.message.clone()
}

/// Opens the capture: V4L2 for devices, FFmpeg then any backend for files and streams.
fn open(kind: SourceKind, path: &str, size: (i32, i32)) -> Result<videoio::VideoCapture, String> {
    let apis: &[(i32, &str)] = match kind {
        SourceKind::Device => &[(videoio::CAP_V4L2, "V4L2")],
        SourceKind::File | SourceKind::Stream => {
            &[(videoio::CAP_FFMPEG, "FFMPEG"), (videoio::CAP_ANY, "any")]
        }
    };
    let params = cvcore::Vector::<i32>::from_slice(&[
        videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
        STREAM_OPEN_TIMEOUT_MS,
        videoio::CAP_PROP_READ_TIMEOUT_MSEC,
        STREAM_READ_TIMEOUT_MS,
    ]);
    let mut tried = Vec::new();
    for (n, &(api, api_name)) in apis.iter().enumerate() {
        // The fallback backends (GStreamer, image sequences) log their own failures loudly;
        // the error returned names every backend tried instead.
        let level = (n > 0)
            .then(|| cvcore::set_log_level(cvcore::LogLevel::LOG_LEVEL_SILENT).ok())
            .flatten();
        let opened = if kind == SourceKind::Stream && api == videoio::CAP_FFMPEG {
            videoio::VideoCapture::from_file_with_params(path, api, &params)
        } else {
            videoio::VideoCapture::from_file(path, api)
        };
        if let Some(l) = level {
            let _ = cvcore::set_log_level(l);
        }
        match opened {
            Ok(mut cap) if cap.is_opened().unwrap_or(false) => {
                if kind == SourceKind::Device {
                    // Requests; a driver may refuse them (quadd checks the frame's size).
                    let _ = cap.set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(size.0));
                    let _ = cap.set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(size.1));
                    let _ = cap.set(videoio::CAP_PROP_BUFFERSIZE, 1.0);
                }
                return Ok(cap);
            }
            Ok(_) if kind == SourceKind::Device => {
                tried.push(format!(
                    "{api_name}: not opened; is it a video capture device?"
                ));
            }
            Ok(_) => tried.push(format!("{api_name}: not opened")),
            Err(e) => tried.push(format!("{api_name}: {}", cv_msg(&e))),
        }
    }
    Err(tried.join("; "))
}

/// Converts `frame` to 8-bit gray in `gray` (continuous).
fn to_gray(frame: &Mat, gray: &mut Mat) -> Result<(), String> {
    if frame.empty() {
        return Err("empty frame".into());
    }
    if frame.depth() != cvcore::CV_8U {
        return Err(format!(
            "unsupported pixel depth (OpenCV type {}), expected 8-bit",
            frame.typ()
        ));
    }
    let code = match frame.channels() {
        1 => return frame.copy_to(gray).map_err(|e| cv_msg(&e)),
        3 => imgproc::COLOR_BGR2GRAY,
        4 => imgproc::COLOR_BGRA2GRAY,
        n => return Err(format!("unsupported channel count {n}")),
    };
    imgproc::cvt_color_def(frame, gray, code).map_err(|e| cv_msg(&e))
}

fn send_frame(out: &mut impl io::Write, grab_ns: u64, pos_ms: f64, gray: &Mat) -> io::Result<()> {
    let pixels = gray
        .data_bytes()
        .map_err(|e| io::Error::other(cv_msg(&e)))?;
    let (w, h) = (gray.cols().max(0) as u32, gray.rows().max(0) as u32);
    write_frame(out, grab_ns, pos_ms, w, h, pixels)?;
    out.flush()
}

fn run(kind: SourceKind, path: &str, size: (i32, i32)) -> io::Result<()> {
    let mut out = BufWriter::with_capacity(1 << 20, io::stdout().lock());
    let mut cap = match open(kind, path, size) {
        Ok(c) => c,
        Err(reason) => {
            write_refused(&mut out, Refusal::Open, &reason)?;
            return out.flush();
        }
    };
    let mut frame = Mat::default();
    let mut gray = Mat::default();
    let first = match cap.read(&mut frame) {
        Ok(true) => to_gray(&frame, &mut gray),
        Ok(false) => Err("the first read returned no frame".into()),
        Err(e) => Err(cv_msg(&e)),
    };
    let grab_ns = monotonic_ns();
    if let Err(reason) = first {
        write_refused(&mut out, Refusal::FirstFrame, &reason)?;
        return out.flush();
    }
    let position_ms = |cap: &videoio::VideoCapture| {
        if kind == SourceKind::File {
            cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN)
        } else {
            f64::NAN
        }
    };
    let rate_hz = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
    let frame_count = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
    write_opened(
        &mut out,
        &Opened {
            backend: cap.get_backend_name().unwrap_or_default(),
            rate_hz: if rate_hz.is_finite() { rate_hz } else { 0.0 },
            frame_count: if frame_count.is_finite() {
                frame_count
            } else {
                0.0
            },
        },
    )?;
    send_frame(&mut out, grab_ns, position_ms(&cap), &gray)?;
    let mut stdin = io::stdin().lock();
    let mut request = [0u8; 1];
    loop {
        match stdin.read(&mut request) {
            Ok(0) => break,
            Ok(_) if request[0] == REQUEST_GRAB => {}
            Ok(_) => continue,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
        let grabbed = cap.grab();
        let grab_ns = monotonic_ns();
        let result = match grabbed {
            Ok(true) => match cap.retrieve_def(&mut frame) {
                Ok(true) => to_gray(&frame, &mut gray),
                Ok(false) => Err("retrieve returned no frame".into()),
                Err(e) => Err(cv_msg(&e)),
            },
            Ok(false) => Err("grab returned no frame".into()),
            Err(e) => Err(cv_msg(&e)),
        };
        match result {
            Ok(()) => send_frame(&mut out, grab_ns, position_ms(&cap), &gray)?,
            Err(reason) => {
                write_grab_failed(&mut out, grab_ns, &reason)?;
                out.flush()?;
            }
        }
    }
    let _ = cap.release();
    Ok(())
}

fn main() -> ExitCode {
    // End with quadd, even if it is killed while a grab blocks here.
    // SAFETY: prctl(PR_SET_PDEATHSIG, SIGKILL) takes plain integer arguments.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    let args: Vec<String> = std::env::args().collect();
    let parsed = match args.as_slice() {
        [_, kind, path, w, h] => SourceKind::parse(kind)
            .zip(w.parse::<i32>().ok())
            .zip(h.parse::<i32>().ok())
            .map(|((k, w), h)| (k, path.clone(), (w, h))),
        _ => None,
    };
    let Some((kind, path, size)) = parsed else {
        eprintln!(
            "quadd-capture: usage: quadd-capture device|file|stream PATH WIDTH HEIGHT \
             (run by quadd --hardware --camera; not meant to be run by hand)"
        );
        return ExitCode::from(2);
    };
    match run(kind, &path, size) {
        Ok(()) => ExitCode::SUCCESS,
        // quadd closed the pipe (it stopped the camera): nothing to report.
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("quadd-capture: {path}: {e}");
            ExitCode::from(1)
        }
    }
}
