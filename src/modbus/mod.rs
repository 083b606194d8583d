//! The Modbus TCP server of `workcell serve`, a protocol leaf on `service` (`[modbus]` in the cell): the PLC pick flow of
//! `/v1/plc/pick` on registers (the map is `map`), through `tokio-modbus`. It shares the PLC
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

mod clients;
mod conn;
pub mod map;
mod transport;

pub use clients::{FIRST_FRAME, IDLE, MAX_CONNECTIONS, PER_CLIENT};

use crate::config::modbus::default_allow;
use crate::service::Service;
use clients::{lock, Clients, Seat};
use conn::{Conn, Device};
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::TcpStream;
use transport::Guarded;

/// Whether the cell of this moment serves a client at `ip` (loopback when the section was removed).
fn allowed(st: &Service, ip: IpAddr) -> bool {
    match st.cell().modbus.as_ref() {
        Some(cfg) => cfg.allows(ip),
        None => default_allow().iter().any(|n| n.contains(ip)),
    }
}

/// The service and transport of a client at `addr`, seated in `clients`; none (the stream is
/// dropped: closed at once) for a client the cell does not allow.
fn open(
    st: &Service,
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
pub async fn serve(listener: tokio::net::TcpListener, st: Service) -> io::Result<()> {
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
