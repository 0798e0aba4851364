//! The thin device layer: open a serial device raw 8N1 in non-blocking mode, and non-blocking
//! `read`/`write`/`poll` on raw descriptors that report a vanished device instead of failing
//! obscurely. Used by the link's I/O thread and by the emulator.

use std::io;
use std::os::fd::RawFd;
use std::path::Path;
use std::time::Duration;

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};

/// Opens `path` at `baud`, raw 8N1, no flow control, non-blocking, input buffer flushed
/// (bytes queued before we opened belong to nobody). `exclusive` takes TIOCEXCL + flock.
pub fn open(path: &Path, baud: u32, exclusive: bool) -> Result<TTYPort, serialport::Error> {
    let name = path.to_string_lossy();
    let mut port = serialport::new(name, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(Duration::ZERO)
        .open_native()?;
    if !exclusive {
        port.set_exclusive(false)?;
    }
    set_nonblocking(std::os::fd::AsRawFd::as_raw_fd(&port))?;
    // Best effort: a pty has no line to clear on some kernels.
    let _ = port.clear(ClearBuffer::Input);
    Ok(port)
}

/// Sets O_NONBLOCK on `fd`.
pub fn set_nonblocking(fd: RawFd) -> io::Result<()> {
    // SAFETY: fcntl with F_GETFL/F_SETFL only reads/writes the descriptor's status flags; an
    // invalid fd yields EBADF, which we return.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        if flags < 0 {
            return Err(io::Error::last_os_error());
        }
        if libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) < 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Result of a non-blocking transfer.
#[derive(Debug)]
pub enum Xfer {
    /// This many bytes moved (> 0).
    Bytes(usize),
    /// Nothing to read / no room to write right now.
    WouldBlock,
    /// The device is gone: end of file, hang-up, EIO, ENXIO, ENODEV, EBADF, ...
    Gone(io::Error),
}

fn classify(ret: isize) -> Xfer {
    if ret > 0 {
        return Xfer::Bytes(ret as usize);
    }
    if ret == 0 {
        return Xfer::Gone(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            "end of file (hang-up)",
        ));
    }
    let err = io::Error::last_os_error();
    match err.kind() {
        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Xfer::WouldBlock,
        _ => Xfer::Gone(err),
    }
}

/// Non-blocking read into `buf` (non-empty).
pub fn read(fd: RawFd, buf: &mut [u8]) -> Xfer {
    // SAFETY: `buf` is a valid, writable region of `buf.len()` bytes for the whole call.
    let ret = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
    classify(ret)
}

/// Non-blocking write of `buf` (non-empty).
pub fn write(fd: RawFd, buf: &[u8]) -> Xfer {
    // SAFETY: `buf` is a valid, readable region of `buf.len()` bytes for the whole call.
    let ret = unsafe { libc::write(fd, buf.as_ptr().cast(), buf.len()) };
    classify(ret)
}

/// Readiness of one descriptor after [`poll`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ready {
    /// Data to read.
    pub readable: bool,
    /// Room to write.
    pub writable: bool,
    /// Hang-up, error or invalid descriptor.
    pub hangup: bool,
}

/// Waits up to `timeout` for readiness of `fds` (descriptor, want-write). Returns one
/// [`Ready`] per descriptor; an interrupted wait returns all-false. Does not allocate.
pub fn poll<const N: usize>(fds: [(RawFd, bool); N], timeout: Duration) -> io::Result<[Ready; N]> {
    let mut pfds = fds.map(|(fd, want_write)| libc::pollfd {
        fd,
        events: libc::POLLIN | if want_write { libc::POLLOUT } else { 0 },
        revents: 0,
    });
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: `pfds` is a valid array of `N` pollfd structs for the whole call.
    let ret = unsafe { libc::poll(pfds.as_mut_ptr(), N as libc::nfds_t, ms) };
    if ret < 0 {
        let err = io::Error::last_os_error();
        if err.kind() == io::ErrorKind::Interrupted {
            return Ok([Ready::default(); N]);
        }
        return Err(err);
    }
    Ok(pfds.map(|p| Ready {
        readable: p.revents & libc::POLLIN != 0,
        writable: p.revents & libc::POLLOUT != 0,
        hangup: p.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0,
    }))
}
