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
//! again); another unit id than the cell's is 0B (gateway target failed to respond). At most
//! `MAX_CONNECTIONS` clients at once (one more is closed at once), each closed after `IDLE` without
//! a request, so a misbehaving client holds neither the HTTP side nor the other clients.

use super::routes::plc::{problem, start, Slot};
use super::state::AppState;
use crate::api::modbus as map;
use crate::config::Cell;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio_modbus::{ExceptionCode, Request, Response, SlaveRequest};

/// Modbus clients at once.
pub const MAX_CONNECTIONS: usize = 16;
/// A connection without a request for this long is closed.
pub const IDLE: Duration = Duration::from_secs(60);
/// The protocol's limits on one request's register count.
const MAX_READ: u16 = 125;
const MAX_WRITE: u16 = 123;

/// What every connection shares: the command block as the PLC wrote it, and the seq of the last
/// trigger taken (whose result the result block shows).
#[derive(Default)]
struct Device {
    command: [u16; map::COMMAND_END],
    current: Option<u64>,
}

/// One connection's service (its permit frees the connection slot when it ends).
struct Conn {
    st: AppState,
    device: Arc<Mutex<Device>>,
    _permit: tokio::sync::OwnedSemaphorePermit,
}

impl Conn {
    fn device(&self) -> std::sync::MutexGuard<'_, Device> {
        self.device.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The whole map as it reads now, laid out for `cell` (the one `cfg` comes from).
    fn registers(&self, cell: &Cell, cfg: &crate::config::modbus::ModbusConfig) -> [u16; map::MAP_END] {
        let (command, current) = {
            let d = self.device();
            (d.command, d.current)
        };
        let mut regs = [0u16; map::MAP_END];
        regs[..map::COMMAND_END].copy_from_slice(&command);
        let store = self.st.plc();
        let running = store.running();
        let answer = current.and_then(|s| store.stored(s));
        let h = map::Handshake {
            echo_seq: if answer.is_some() {
                current.unwrap_or(0) as u16
            } else {
                0
            },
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
            match start(&self.st, req, Instant::now(), "modbus") {
                Slot::Busy => return Err(ExceptionCode::ServerDeviceBusy),
                Slot::Stored(_) | Slot::Running | Slot::Started => {}
            }
            next[map::TRIGGER] = 0;
            d.current = Some(seq);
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
        std::future::ready(self.handle(req))
    }
}

/// A connection that ends with `TimedOut` when no byte arrives for `idle`.
struct Idle {
    io: tokio::net::TcpStream,
    idle: Duration,
    deadline: Pin<Box<tokio::time::Sleep>>,
}

impl Idle {
    fn new(io: tokio::net::TcpStream, idle: Duration) -> Idle {
        Idle {
            io,
            idle,
            deadline: Box::pin(tokio::time::sleep(idle)),
        }
    }
}

impl AsyncRead for Idle {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let this = &mut *self;
        match Pin::new(&mut this.io).poll_read(cx, buf) {
            Poll::Ready(r) => {
                let next = tokio::time::Instant::now() + this.idle;
                this.deadline.as_mut().reset(next);
                Poll::Ready(r)
            }
            Poll::Pending => match this.deadline.as_mut().poll(cx) {
                Poll::Ready(()) => Poll::Ready(Err(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "modbus client idle",
                ))),
                Poll::Pending => Poll::Pending,
            },
        }
    }
}

impl AsyncWrite for Idle {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

/// Serves Modbus TCP on `listener` until the task is dropped; a failed accept (e.g. out of
/// descriptors) is waited out, not fatal.
pub async fn serve_modbus(listener: tokio::net::TcpListener, st: AppState) -> std::io::Result<()> {
    let server = tokio_modbus::server::tcp::Server::new(listener);
    let device = Arc::new(Mutex::new(Device::default()));
    let open = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let on_connected = |stream: tokio::net::TcpStream, _addr: std::net::SocketAddr| {
        let permit = open.clone().try_acquire_owned().ok();
        let (st, device) = (st.clone(), device.clone());
        async move {
            let Some(permit) = permit else {
                // Over the limit: the stream is dropped, the connection closed.
                return Ok(None);
            };
            let _ = stream.set_nodelay(true);
            let conn = Conn {
                st,
                device,
                _permit: permit,
            };
            Ok(Some((conn, Idle::new(stream, IDLE))))
        }
    };
    loop {
        if server.serve(&on_connected, |_err| {}).await.is_err() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
