//! `.tlog` writer: the raw MAVLink stream of a link, both directions, in the standard telemetry
//! log format MAVProxy, QGroundControl, MAVExplorer and pymavlink read — each frame preceded by
//! an 8-byte big-endian timestamp [µs since the UNIX epoch] — so `quadd convert` and those tools
//! open a hardware run's traffic.
//!
//! The writer is a tee: [`TlogWriter::sent`] takes each frame as it was written to the device
//! (the [`crate::Encoder`] output), [`TlogWriter::received`] takes the raw bytes as they were
//! read and cuts them into frames (a chunk may end mid-frame; the rest comes with the next
//! chunk). A received frame is logged with the time of the chunk that completed it. Only
//! frames whose checksum verifies against the dialect (MAVLink 1 and 2, signed frames with
//! their signature) are written; bytes between them (line noise, frames of ids the dialect does
//! not know, torn frames) are counted in [`TlogStats::skipped_rx_bytes`], never written. Frames
//! are written whole, in the order they were handed in, through a buffered writer.
//!
//! The link's I/O thread owns the writer when a [`crate::link::Taps`] carries one
//! ([`crate::Link::open_with`]): it hands every chunk it reads to
//! [`TlogWriter::received_with`] (which also passes each frame on, e.g. to a ground station)
//! and each frame it queues for the device to [`TlogWriter::sent`] — on that thread, never on
//! the caller's control loop; nothing here blocks on anything but the file. The frame
//! splitting is [`FrameSplitter`]'s, whose buffer is allocated once ([`MAX_FRAME`] × 4) and
//! reused.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use mavlink::{Message, calculate_crc};

use crate::MavMessage;

/// Longest MAVLink frame: MAVLink 2 header, 255 payload bytes, checksum, signature [bytes].
pub const MAX_FRAME: usize = 10 + 255 + 2 + 13;

/// A tlog failure.
#[derive(Debug, thiserror::Error)]
pub enum TlogError {
    /// The file could not be created or written.
    #[error("tlog {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// What went into the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TlogStats {
    /// Frames logged from the vehicle.
    pub frames_rx: u64,
    /// Frames logged to the vehicle.
    pub frames_tx: u64,
    /// Bytes written to the file (timestamps included).
    pub bytes: u64,
    /// Received bytes that formed no valid frame (not written).
    pub skipped_rx_bytes: u64,
}

/// The `.tlog` beside an MCAP log: `run.mcap` → `run.tlog`.
pub fn tlog_path(mcap: &Path) -> PathBuf {
    mcap.with_extension("tlog")
}

/// Now, in µs since the UNIX epoch (the tlog time base).
pub fn unix_time_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}

/// Length of the valid frame at the start of `b`: `Ok(Some(n))`; `Ok(None)`: more bytes
/// needed; `Err(())`: not a frame here.
fn frame_at(b: &[u8]) -> Result<Option<usize>, ()> {
    let (hdr, v2) = match b.first() {
        Some(0xFD) => (10, true),
        Some(0xFE) => (6, false),
        Some(_) => return Err(()),
        None => return Ok(None),
    };
    if b.len() < hdr {
        return Ok(None);
    }
    let len = usize::from(b[1]);
    let (msgid, signed) = if v2 {
        if b[2] & !0x01 != 0 {
            return Err(());
        }
        (u32::from_le_bytes([b[7], b[8], b[9], 0]), b[2] & 0x01 != 0)
    } else {
        (u32::from(b[5]), false)
    };
    if MavMessage::default_message_from_id(msgid).is_none() {
        return Err(());
    }
    let body = hdr + len;
    let total = body + 2 + if signed { 13 } else { 0 };
    if b.len() < total {
        return Ok(None);
    }
    let crc = u16::from_le_bytes([b[body], b[body + 1]]);
    if calculate_crc(&b[1..body], MavMessage::extra_crc(msgid)) == crc {
        Ok(Some(total))
    } else {
        Err(())
    }
}

/// Cuts a byte stream, read in chunks of any size, into the valid MAVLink frames it holds (see
/// the [module docs](self) for what counts as valid); bytes that belong to no valid frame are
/// counted, never returned.
#[derive(Debug, Clone)]
pub struct FrameSplitter {
    buf: Vec<u8>,
    skipped: u64,
}

impl Default for FrameSplitter {
    fn default() -> Self {
        Self {
            buf: Vec::with_capacity(4 * MAX_FRAME),
            skipped: 0,
        }
    }
}

impl FrameSplitter {
    /// Appends `bytes` and calls `frame` with every frame they complete, in stream order; a
    /// trailing partial frame waits for the next call. An error of `frame` stops the split
    /// and is returned; the frames after it stay buffered.
    pub fn push<E>(
        &mut self,
        bytes: &[u8],
        mut frame: impl FnMut(&[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        self.buf.extend_from_slice(bytes);
        let mut p = 0;
        let mut res = Ok(());
        while p < self.buf.len() {
            match frame_at(&self.buf[p..]) {
                Ok(Some(n)) => {
                    res = frame(&self.buf[p..p + n]);
                    p += n;
                    if res.is_err() {
                        break;
                    }
                }
                Ok(None) => break,
                Err(()) => {
                    self.skipped += 1;
                    p += 1;
                }
            }
        }
        self.buf.drain(..p);
        // A partial "frame" longer than any frame is garbage.
        if self.buf.len() > MAX_FRAME && res.is_ok() {
            let extra = self.buf.len() - MAX_FRAME;
            self.skipped += extra as u64;
            self.buf.drain(..extra);
        }
        res
    }

    /// Bytes that formed no valid frame so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Bytes waiting for the rest of their frame.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Drops the buffered bytes (counted as skipped), e.g. when the device was reopened.
    pub fn reset(&mut self) {
        self.skipped += self.buf.len() as u64;
        self.buf.clear();
    }
}

/// The tee writing one `.tlog`.
pub struct TlogWriter<W: Write = BufWriter<File>> {
    out: W,
    path: PathBuf,
    rx: FrameSplitter,
    stats: TlogStats,
}

impl<W: Write> std::fmt::Debug for TlogWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlogWriter")
            .field("path", &self.path)
            .field("buffered_rx", &self.rx.buffered())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl TlogWriter<BufWriter<File>> {
    /// Creates (truncates) the file at `path`.
    pub fn create(path: &Path) -> Result<Self, TlogError> {
        let file = File::create(path).map_err(|source| TlogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self::new(BufWriter::with_capacity(64 * 1024, file), path))
    }
}

impl<W: Write> TlogWriter<W> {
    /// A tee writing to `out`; `path` names it in errors.
    pub fn new(out: W, path: &Path) -> Self {
        Self {
            out,
            path: path.to_path_buf(),
            rx: FrameSplitter::default(),
            stats: TlogStats::default(),
        }
    }

    fn io(&self, source: std::io::Error) -> TlogError {
        TlogError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn record(&mut self, t_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        let res = self
            .out
            .write_all(&t_us.to_be_bytes())
            .and_then(|()| self.out.write_all(frame));
        res.map_err(|e| self.io(e))?;
        self.stats.bytes += 8 + frame.len() as u64;
        Ok(())
    }

    /// One frame sent to the vehicle at `t_us` [µs since the epoch], exactly as written.
    pub fn sent(&mut self, t_us: u64, frame: &[u8]) -> Result<(), TlogError> {
        self.record(t_us, frame)?;
        self.stats.frames_tx += 1;
        Ok(())
    }

    /// Bytes read from the vehicle at `t_us` [µs since the epoch]: every frame they complete is
    /// logged; a trailing partial frame waits for the next call.
    pub fn received(&mut self, t_us: u64, bytes: &[u8]) -> Result<(), TlogError> {
        self.received_with(t_us, bytes, |_| {})
    }

    /// As [`TlogWriter::received`], and also hands each logged frame to `also` (e.g. to
    /// forward it to a ground station) — the stream is cut into frames once.
    pub fn received_with(
        &mut self,
        t_us: u64,
        bytes: &[u8],
        mut also: impl FnMut(&[u8]),
    ) -> Result<(), TlogError> {
        let (out, stats) = (&mut self.out, &mut self.stats);
        let res = self.rx.push(bytes, |f| {
            out.write_all(&t_us.to_be_bytes())
                .and_then(|()| out.write_all(f))?;
            stats.bytes += 8 + f.len() as u64;
            stats.frames_rx += 1;
            also(f);
            Ok(())
        });
        self.stats.skipped_rx_bytes = self.rx.skipped();
        res.map_err(|e| self.io(e))
    }

    /// What was logged so far.
    pub fn stats(&self) -> TlogStats {
        self.stats
    }

    /// Flushes the buffered frames to the file (e.g. once a second).
    pub fn flush(&mut self) -> Result<(), TlogError> {
        let res = self.out.flush();
        res.map_err(|e| self.io(e))
    }

    /// Flushes and closes; a partial received frame is counted as skipped.
    pub fn finish(mut self) -> Result<TlogStats, TlogError> {
        self.rx.reset();
        self.stats.skipped_rx_bytes = self.rx.skipped();
        self.flush()?;
        Ok(self.stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA};
    use crate::{Decoder, Encoder};

    #[test]
    fn received_bytes_in_any_chunking_become_the_same_frames_with_garbage_skipped() {
        // GIVEN 30 frames with 5 garbage bytes after every tenth, fed in 7-byte chunks
        let mut enc = Encoder::new(1, 1, None);
        let mut stream = Vec::new();
        let mut frames = Vec::new();
        for i in 0..30u32 {
            let m = if i % 3 == 0 {
                MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
            } else {
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: i,
                    ..Default::default()
                })
            };
            let f = enc.encode(&m).to_vec();
            stream.extend_from_slice(&f);
            frames.push(f);
            if i % 10 == 9 {
                stream.extend_from_slice(&[1, 2, 3, 0xFD, 9]);
            }
        }
        let mut tee = TlogWriter::new(Vec::new(), Path::new("mem"));
        let mut sent = Encoder::new(255, 190, None);
        for (k, chunk) in stream.chunks(7).enumerate() {
            tee.received(1000 + k as u64, chunk).unwrap();
            if k == 3 {
                let f = sent.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
                tee.sent(2000, f).unwrap();
            }
        }
        let stats = tee.stats();
        assert_eq!((stats.frames_rx, stats.frames_tx), (30, 1));
        // The last garbage ends in a possible frame start (0xFD, 9): it waits for more bytes,
        // and counts as skipped when the log is finished.
        assert_eq!(stats.skipped_rx_bytes, 13);
        let bytes = tee.out.clone();
        assert_eq!(stats.bytes, bytes.len() as u64);
        assert_eq!(tee.finish().unwrap().skipped_rx_bytes, 15);
        // THEN the file is timestamp + frame records: strip the timestamps and decode.
        let mut p = 0;
        let mut raw = Vec::new();
        let mut times = Vec::new();
        while p < bytes.len() {
            times.push(u64::from_be_bytes(bytes[p..p + 8].try_into().unwrap()));
            let n = frame_at(&bytes[p + 8..]).unwrap().unwrap();
            raw.push(bytes[p + 8..p + 8 + n].to_vec());
            p += 8 + n;
        }
        let rx: Vec<_> = raw.iter().filter(|f| f[5] == 1).cloned().collect();
        assert_eq!(rx, frames);
        assert!(times.windows(2).filter(|w| w[1] < w[0]).count() <= 1);
        let mut dec = Decoder::default();
        for f in &raw {
            dec.push(f);
        }
        assert_eq!(std::iter::from_fn(|| dec.next_frame()).count(), 31);
    }

    #[test]
    fn tlog_goes_beside_the_mcap() {
        assert_eq!(
            tlog_path(Path::new("/x/run.mcap")),
            PathBuf::from("/x/run.tlog")
        );
    }
}
