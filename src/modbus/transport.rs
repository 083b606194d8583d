//! The guarded transport: MBAP frames read as they arrive, a bad header closes the connection, a
//! write out of range is handed on empty (see the module's documentation), the deadline of the
//! connection's `Link` enforced.

use super::clients::Link;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::oneshot;

/// The protocol's limits on one request's register count.
pub(super) const MAX_READ: u16 = 125;
pub(super) const MAX_WRITE: u16 = 123;
/// The MBAP length field's bounds: a unit id and a function code at least, a 253-byte PDU at most.
const MIN_LEN: usize = 2;
const MAX_LEN: usize = 254;
/// The length of a function-16 frame with the most data its byte count can declare (255 bytes).
const MAX_WRITE_FRAME_LEN: usize = 1 + 6 + 255;
/// Function 16, write multiple registers.
const WRITE_MULTIPLE: u8 = 0x10;

/// A connection's bytes as tokio-modbus reads them: whole MBAP frames (`Frames`), and an error —
/// which closes the connection — on a bad header, at the link's deadline, or once evicted.
pub(super) struct Guarded {
    pub(super) io: TcpStream,
    pub(super) link: Arc<Link>,
    /// Ends when `Clients` evicts the connection (none once seen).
    pub(super) evicted: Option<oneshot::Receiver<()>>,
    pub(super) timer: Pin<Box<tokio::time::Sleep>>,
    pub(super) frames: Frames,
}

impl Guarded {
    pub(super) fn new(io: TcpStream, link: Arc<Link>, evicted: oneshot::Receiver<()>) -> Guarded {
        let at = tokio::time::Instant::from_std(link.deadline());
        Guarded {
            io,
            link,
            evicted: Some(evicted),
            timer: Box::pin(tokio::time::sleep_until(at)),
            frames: Frames::default(),
        }
    }

    /// An error once evicted or past the deadline; otherwise both are armed to wake the task.
    fn watch(&mut self, cx: &mut Context<'_>) -> io::Result<()> {
        let evicted = match self.evicted.as_mut() {
            Some(rx) => Pin::new(rx).poll(cx).is_ready(),
            None => true,
        };
        if evicted {
            self.evicted = None;
            return Err(io::Error::new(
                io::ErrorKind::ConnectionAborted,
                "modbus client evicted",
            ));
        }
        let at = tokio::time::Instant::from_std(self.link.deadline());
        if self.timer.deadline() != at {
            self.timer.as_mut().reset(at);
        }
        match self.timer.as_mut().poll(cx) {
            Poll::Ready(()) => Err(io::Error::new(io::ErrorKind::TimedOut, "modbus client idle")),
            Poll::Pending => Ok(()),
        }
    }
}

impl AsyncRead for Guarded {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = &mut *self;
        this.watch(cx)?;
        while this.frames.out.is_empty() {
            let mut tmp = [0u8; 512];
            let mut got = ReadBuf::new(&mut tmp);
            ready!(Pin::new(&mut this.io).poll_read(cx, &mut got))?;
            if got.filled().is_empty() {
                // The client closed (a partial frame is dropped with it).
                return Poll::Ready(Ok(()));
            }
            this.frames.push(got.filled())?;
        }
        let n = buf.remaining().min(this.frames.out.len());
        buf.put_slice(&this.frames.out[..n]);
        this.frames.out.drain(..n);
        Poll::Ready(Ok(()))
    }
}

impl AsyncWrite for Guarded {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        // A client that stops reading its answers is closed at the deadline too.
        self.watch(cx)?;
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        self.watch(cx)?;
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

/// The bytes of the frame being received (`raw`), and the whole frames ready to be read (`out`).
#[derive(Default)]
pub(super) struct Frames {
    pub(super) raw: Vec<u8>,
    pub(super) out: Vec<u8>,
}

impl Frames {
    /// Takes `bytes` in: every whole frame moves to `out` (with its PDU `substitute`d); a bad header
    /// is an `InvalidData` error as soon as its bytes are in.
    fn push(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.raw.extend_from_slice(bytes);
        while let Some(n) = frame_len(&self.raw).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))? {
            let frame: Vec<u8> = self.raw.drain(..n).collect();
            match frame.get(7..).and_then(substitute) {
                Some(pdu) => {
                    // Transaction and protocol id, the new length, the unit id; the new PDU.
                    self.out.extend_from_slice(&frame[..4]);
                    self.out.extend_from_slice(&[0, pdu.len() as u8 + 1, frame[6]]);
                    self.out.extend_from_slice(pdu);
                }
                None => self.out.extend_from_slice(&frame),
            }
        }
        Ok(())
    }
}

/// The length of the MBAP frame `raw` starts with once it is all there (none before); an error as
/// soon as the bytes in show a bad header (see the module's doc).
fn frame_len(raw: &[u8]) -> Result<Option<usize>, &'static str> {
    let word = |i: usize| {
        raw.get(i..i + 2)
            .map(|w| usize::from(u16::from_be_bytes([w[0], w[1]])))
    };
    if word(2).is_some_and(|p| p != 0) {
        return Err("modbus: protocol id not 0");
    }
    let Some(len) = word(4) else {
        return Ok(None);
    };
    if !(MIN_LEN..=MAX_WRITE_FRAME_LEN).contains(&len) {
        return Err("modbus: bad MBAP length");
    }
    if len > MAX_LEN {
        // Only a function-16 write may be longer (answered 03); wait for its function code.
        match raw.get(7) {
            None => return Ok(None),
            Some(&f) if f != WRITE_MULTIPLE => return Err("modbus: bad MBAP length"),
            Some(_) => {}
        }
    }
    Ok((raw.len() >= 6 + len).then_some(6 + len))
}

/// The PDU tokio-modbus is handed instead of a write of several values that it would reject by
/// closing the connection (a PDU over its 253 bytes, a count the byte count does not match) or panic
/// on (function 15 with more coils than bytes): that function's empty write, which the service
/// answers 03 (function 16 out of range) or 01 (15 and 23, not served). None: the PDU as it is.
fn substitute(pdu: &[u8]) -> Option<&'static [u8]> {
    match *pdu.first()? {
        WRITE_MULTIPLE if write_in_range(pdu) => None,
        WRITE_MULTIPLE => Some(&[WRITE_MULTIPLE, 0, 0, 0, 0, 0]),
        0x0f => Some(&[0x0f, 0, 0, 0, 0, 0]),
        0x17 => Some(&[0x17, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
        _ => None,
    }
}

/// Whether a function-16 PDU writes 1–123 registers with a byte count of twice that, and that data.
fn write_in_range(pdu: &[u8]) -> bool {
    let [_, _, _, hi, lo, bytes, ..] = *pdu else {
        return false;
    };
    let (count, bytes) = (u16::from_be_bytes([hi, lo]), usize::from(bytes));
    (1..=MAX_WRITE).contains(&count) && bytes == 2 * usize::from(count) && pdu.len() == 6 + bytes
}
