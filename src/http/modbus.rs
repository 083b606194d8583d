//! The Modbus TCP server of `workcell serve` (`[modbus]` in the cell): the PLC pick flow of
//! `/v1/plc/pick` on registers (the map is `api::modbus`), through `tokio-modbus`. It shares the PLC
//! answer store with the HTTP route: one motion per seq whichever way it comes, BUSY while a pick
//! runs, a result readable until the next seq.
//!
//! Functions: 03 and 04 read the map (both the same registers), 06 and 16 write the command block;
//! anything else is exception 01 (illegal function). An address outside the map, or a write outside
//! the command block, is 02 (illegal data address); a count of 0 or above the protocol's limit (125
//! read, 123 written), a seq of 0 or an unknown target index with a trigger is 03 (illegal data
//! value); a trigger while another seq is being picked is 06 (server busy: nothing written, send it
//! again); another unit id than the cell's is 0B (gateway target failed to respond).
//!
//! Who is served, and for how long (so that idle, trickling or garbage-sending clients cannot lock
//! the PLC out):
//! - Only clients whose address is in `[modbus] allow` (default loopback), checked when a client
//!   connects under the cell of that moment; any other connection is closed at once.
//! - At most `PER_CLIENT` connections per client address and `MAX_CONNECTIONS` in all. One more is
//!   not refused: it evicts (closes) one of that address's connections, or of all of them when the
//!   server is full — the oldest of those that never sent a request, else the one idle longest. A
//!   PLC that has sent a request is never evicted for a client that has not.
//! - A connection is closed `FIRST_FRAME` after it opened until its first request, then `IDLE` after
//!   its last request. Only a whole request counts (the service records it), not bytes: a client
//!   trickling a byte at a time is closed as if idle.
//! - The transport (`Guarded`) reads MBAP frames as they arrive and closes the connection as soon as
//!   a header is bad: a protocol id other than 0, or a length field (unit id and PDU) under 2 or over
//!   254 (the 260-byte ADU). The one exception is a function-16 write, whose byte count can declare
//!   up to 255 bytes (length 262): it is read whole, and a write whose count is out of range (0 or
//!   over 123 registers, a byte count other than twice that, or data of another length) is handed
//!   on as the empty write of the same transaction, which the service answers 03 — tokio-modbus
//!   would reject the frame itself (a PDU over 253 bytes) and close the connection. Functions 15
//!   and 23 (not served) are handed on empty too, answered 01: tokio-modbus panics on a function
//!   15 that counts more coils than it carries.

use super::plc_store::{Ask, Slot, Stored};
use super::routes::plc::{problem, start};
use super::state::AppState;
use crate::api::modbus as map;
use crate::config::modbus::default_allow;
use crate::config::Cell;
use std::future::Future;
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{ready, Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::sync::oneshot;
use tokio_modbus::{ExceptionCode, Request, Response, SlaveRequest};

/// Modbus connections at once.
pub const MAX_CONNECTIONS: usize = 16;
/// Modbus connections at once from one client address.
pub const PER_CLIENT: usize = 4;
/// A connection without a request for this long is closed.
pub const IDLE: Duration = Duration::from_secs(60);
/// A connection that has not sent a whole request this long after it opened is closed.
pub const FIRST_FRAME: Duration = Duration::from_secs(5);
/// The protocol's limits on one request's register count.
const MAX_READ: u16 = 125;
const MAX_WRITE: u16 = 123;
/// The MBAP length field's bounds: a unit id and a function code at least, a 253-byte PDU at most.
const MIN_LEN: usize = 2;
const MAX_LEN: usize = 254;
/// The length of a function-16 frame with the most data its byte count can declare (255 bytes).
const MAX_WRITE_FRAME_LEN: usize = 1 + 6 + 255;
/// Function 16, write multiple registers.
const WRITE_MULTIPLE: u8 = 0x10;

/// `m` locked; a panic elsewhere while it was held leaves plain data, still usable.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What the result block shows: the answer of the last trigger's request, or the refusal of a
/// trigger the store did not take (`SEQ_REUSED`, an unknown camera).
enum Current {
    Ask(Ask),
    Refused(Arc<Stored>),
}

/// What every connection shares: the command block as the PLC wrote it, and the last trigger taken.
#[derive(Default)]
struct Device {
    command: [u16; map::COMMAND_END],
    current: Option<Current>,
}

/// One connection's service (its seat in `Clients` is given up when it ends).
struct Conn {
    st: AppState,
    device: Arc<Mutex<Device>>,
    link: Arc<Link>,
    _seat: Seat,
}

impl Conn {
    fn device(&self) -> MutexGuard<'_, Device> {
        lock(&self.device)
    }

    /// The whole map as it reads now, laid out for `cell` (the one `cfg` comes from).
    fn registers(&self, cell: &Cell, cfg: &crate::config::modbus::ModbusConfig) -> [u16; map::MAP_END] {
        let store = self.st.plc();
        let (command, answer) = {
            let d = self.device();
            let answer = match &d.current {
                Some(Current::Ask(ask)) => store.answer_of(ask),
                Some(Current::Refused(r)) => Some(r.clone()),
                None => None,
            };
            (d.command, answer)
        };
        let mut regs = [0u16; map::MAP_END];
        regs[..map::COMMAND_END].copy_from_slice(&command);
        let camera = cfg
            .camera
            .clone()
            .or_else(|| cell.cameras.first().map(|c| c.id.clone()))
            .unwrap_or_default();
        let running = store.running(&camera);
        let h = map::Handshake {
            echo_seq: answer.as_ref().map_or(0, |a| a.flat.seq as u16),
            ready: running.is_none() && problem(&self.st, cfg.camera.as_deref()).is_none(),
            busy_seq: running.unwrap_or(0) as u16,
            status: answer
                .as_ref()
                .map_or(0, |a| a.flat.status.min(u32::from(u16::MAX)) as u16),
        };
        let layout = crate::api::Layout::of(cell);
        map::fill(
            &mut regs,
            h,
            answer.as_ref().map(|a| &a.flat),
            &layout,
            &map::Codec::of(cfg),
        );
        regs
    }

    /// Applies a write to the command block at `offset`; with the trigger set, takes the command.
    fn write(
        &self,
        cell: &Cell,
        cfg: &crate::config::modbus::ModbusConfig,
        offset: usize,
        values: &[u16],
    ) -> Result<(), ExceptionCode> {
        if offset + values.len() > map::COMMAND_END {
            return Err(ExceptionCode::IllegalDataAddress);
        }
        let mut d = self.device();
        let mut next = d.command;
        next[offset..offset + values.len()].copy_from_slice(values);
        if next[map::TRIGGER] == 1 {
            let req = map::command(&next, cell, cfg).map_err(|_| ExceptionCode::IllegalDataValue)?;
            let seq = req.seq;
            let refused = |code| {
                let layout = crate::api::Layout::of(cell);
                let flat = crate::api::Flat::refusal(&layout, code, seq);
                let text = flat.render(&layout).into();
                Current::Refused(Arc::new(Stored { text, flat }))
            };
            d.current = Some(match start(&self.st, req, Instant::now(), "modbus") {
                Ok((_, Slot::Busy)) => return Err(ExceptionCode::ServerDeviceBusy),
                Ok((_, Slot::Reused)) => refused(crate::error::ErrorCode::SeqReused),
                Ok((ask, Slot::Stored(_) | Slot::Running | Slot::Started)) => Current::Ask(ask),
                Err(code) => refused(code),
            });
            next[map::TRIGGER] = 0;
        } else if next[map::TRIGGER] != 0 {
            return Err(ExceptionCode::IllegalDataValue);
        }
        d.command = next;
        Ok(())
    }

    fn handle(&self, req: SlaveRequest<'_>) -> Result<Option<Response>, ExceptionCode> {
        // One cell for the whole request (a reload meanwhile cannot mix two).
        let cell = self.st.cell();
        // The section was removed by a reload: the server stays up but has no device.
        let Some(cfg) = cell.modbus.as_ref() else {
            return Err(ExceptionCode::GatewayPathUnavailable);
        };
        if req.slave != cfg.unit_id {
            return Err(ExceptionCode::GatewayTargetDevice);
        }
        let base = usize::from(cfg.register_base);
        let offset = |addr: u16, count: usize| -> Result<usize, ExceptionCode> {
            let a = usize::from(addr);
            match a.checked_sub(base) {
                Some(o) if o + count <= map::MAP_END => Ok(o),
                _ => Err(ExceptionCode::IllegalDataAddress),
            }
        };
        match req.request {
            Request::ReadHoldingRegisters(addr, n) | Request::ReadInputRegisters(addr, n) => {
                if n == 0 || n > MAX_READ {
                    return Err(ExceptionCode::IllegalDataValue);
                }
                let o = offset(addr, usize::from(n))?;
                let regs = self.registers(&cell, cfg);
                let words = regs[o..o + usize::from(n)].to_vec();
                Ok(Some(match req.request {
                    Request::ReadInputRegisters(..) => Response::ReadInputRegisters(words),
                    _ => Response::ReadHoldingRegisters(words),
                }))
            }
            Request::WriteSingleRegister(addr, v) => {
                let o = offset(addr, 1)?;
                self.write(&cell, cfg, o, &[v])?;
                Ok(Some(Response::WriteSingleRegister(addr, v)))
            }
            Request::WriteMultipleRegisters(addr, ref values) => {
                let n = values.len();
                if n == 0 || n > usize::from(MAX_WRITE) {
                    return Err(ExceptionCode::IllegalDataValue);
                }
                let o = offset(addr, n)?;
                self.write(&cell, cfg, o, values)?;
                Ok(Some(Response::WriteMultipleRegisters(addr, n as u16)))
            }
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

impl tokio_modbus::server::Service for Conn {
    type Request = SlaveRequest<'static>;
    type Response = Option<Response>;
    type Exception = ExceptionCode;
    type Future = std::future::Ready<Result<Self::Response, Self::Exception>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        // A whole request (tokio-modbus decoded it): the connection is active.
        self.link.touch();
        std::future::ready(self.handle(req))
    }
}

/// One connection's activity, shared by its service (which records requests), its transport (which
/// closes it at its deadline) and `Clients` (which picks whom to evict).
struct Link {
    opened: Instant,
    last_request: Mutex<Option<Instant>>,
}

impl Link {
    fn new() -> Link {
        Link {
            opened: Instant::now(),
            last_request: Mutex::new(None),
        }
    }

    fn touch(&self) {
        *lock(&self.last_request) = Some(Instant::now());
    }

    /// When the connection is closed unless a request comes first.
    fn deadline(&self) -> Instant {
        match *lock(&self.last_request) {
            None => self.opened + FIRST_FRAME,
            Some(t) => t + IDLE,
        }
    }

    /// The eviction order, least first: connections that never sent a request (the oldest first),
    /// then those that did (the one idle longest first).
    fn rank(&self) -> (bool, Instant) {
        match *lock(&self.last_request) {
            None => (false, self.opened),
            Some(t) => (true, t),
        }
    }
}

/// One open connection: dropping `_close` closes it (its transport sees the channel end).
struct Entry {
    id: u64,
    ip: IpAddr,
    link: Arc<Link>,
    _close: oneshot::Sender<()>,
}

/// The open connections, and who is evicted for a new one.
#[derive(Default)]
struct Clients {
    next_id: u64,
    open: Vec<Entry>,
}

impl Clients {
    /// Seats a connection from `ip`, first evicting one of `ip`'s when it has `PER_CLIENT`, or one
    /// of all when there are `MAX_CONNECTIONS`: (its id, link, eviction signal).
    fn admit(&mut self, ip: IpAddr) -> (u64, Arc<Link>, oneshot::Receiver<()>) {
        if self.open.iter().filter(|e| e.ip == ip).count() >= PER_CLIENT {
            self.evict(|e| e.ip == ip);
        }
        if self.open.len() >= MAX_CONNECTIONS {
            self.evict(|_| true);
        }
        self.next_id += 1;
        let link = Arc::new(Link::new());
        let (close, evicted) = oneshot::channel();
        self.open.push(Entry {
            id: self.next_id,
            ip,
            link: link.clone(),
            _close: close,
        });
        (self.next_id, link, evicted)
    }

    /// Closes the least-ranked connection of those `among` selects.
    fn evict(&mut self, among: impl Fn(&Entry) -> bool) {
        let victim = (self.open.iter().enumerate())
            .filter(|(_, e)| among(e))
            .min_by_key(|(_, e)| e.link.rank())
            .map(|(i, _)| i);
        if let Some(i) = victim {
            self.open.swap_remove(i);
        }
    }
}

/// A connection's place in `Clients`, given up when its service ends.
struct Seat {
    id: u64,
    clients: Arc<Mutex<Clients>>,
}

impl Drop for Seat {
    fn drop(&mut self) {
        lock(&self.clients).open.retain(|e| e.id != self.id);
    }
}

/// A connection's bytes as tokio-modbus reads them: whole MBAP frames (`Frames`), and an error —
/// which closes the connection — on a bad header, at the link's deadline, or once evicted.
struct Guarded {
    io: TcpStream,
    link: Arc<Link>,
    /// Ends when `Clients` evicts the connection (none once seen).
    evicted: Option<oneshot::Receiver<()>>,
    timer: Pin<Box<tokio::time::Sleep>>,
    frames: Frames,
}

impl Guarded {
    fn new(io: TcpStream, link: Arc<Link>, evicted: oneshot::Receiver<()>) -> Guarded {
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
struct Frames {
    raw: Vec<u8>,
    out: Vec<u8>,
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

/// Whether the cell of this moment serves a client at `ip` (loopback when the section was removed).
fn allowed(st: &AppState, ip: IpAddr) -> bool {
    match st.cell().modbus.as_ref() {
        Some(cfg) => cfg.allows(ip),
        None => default_allow().iter().any(|n| n.contains(ip)),
    }
}

/// The service and transport of a client at `addr`, seated in `clients`; none (the stream is
/// dropped: closed at once) for a client the cell does not allow.
fn open(
    st: &AppState,
    device: &Arc<Mutex<Device>>,
    clients: &Arc<Mutex<Clients>>,
    stream: TcpStream,
    addr: SocketAddr,
) -> Option<(Conn, Guarded)> {
    let ip = addr.ip().to_canonical();
    if !allowed(st, ip) {
        return None;
    }
    let (id, link, evicted) = lock(clients).admit(ip);
    let _ = stream.set_nodelay(true);
    let conn = Conn {
        st: st.clone(),
        device: device.clone(),
        link: link.clone(),
        _seat: Seat {
            id,
            clients: clients.clone(),
        },
    };
    Some((conn, Guarded::new(stream, link, evicted)))
}

/// Serves Modbus TCP on `listener` until the task is dropped; a failed accept (e.g. out of
/// descriptors) is waited out, not fatal.
pub async fn serve_modbus(listener: tokio::net::TcpListener, st: AppState) -> io::Result<()> {
    let server = tokio_modbus::server::tcp::Server::new(listener);
    let device = Arc::new(Mutex::new(Device::default()));
    let clients = Arc::new(Mutex::new(Clients::default()));
    let on_connected = |stream: TcpStream, addr: SocketAddr| {
        std::future::ready(Ok(open(&st, &device, &clients, stream, addr)))
    };
    loop {
        if server.serve(&on_connected, |_err| {}).await.is_err() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
