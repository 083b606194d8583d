//! One Modbus connection's service: the map's registers read, the command block written, a trigger
//! handed to the PLC pick flow (`service::plc`).

use super::clients::{lock, Link, Seat};
use super::map;
use super::transport::{MAX_READ, MAX_WRITE};
use crate::config::Cell;
use crate::service::plc::{problem, start, Ask, Slot, Stored, Via};
use crate::service::Service;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use tokio_modbus::{ExceptionCode, Request, Response, SlaveRequest};

/// What the result block shows: the answer of the last trigger's request, or the refusal of a
/// trigger the store did not take (`SEQ_REUSED`, an unknown camera).
pub(super) enum Current {
    Ask(Ask),
    Refused(Arc<Stored>),
}

/// What every connection shares: the command block as the PLC wrote it, and the last trigger taken.
#[derive(Default)]
pub(super) struct Device {
    pub(super) command: [u16; map::COMMAND_END],
    pub(super) current: Option<Current>,
}

/// One connection's service (its seat in `Clients` is given up when it ends).
pub(super) struct Conn {
    pub(super) st: Service,
    pub(super) device: Arc<Mutex<Device>>,
    pub(super) link: Arc<Link>,
    pub(super) _seat: Seat,
}

impl Conn {
    pub(super) fn device(&self) -> MutexGuard<'_, Device> {
        lock(&self.device)
    }

    /// The whole map as it reads now, laid out for `cell` (the one `cfg` comes from).
    pub(super) fn registers(
        &self,
        cell: &Cell,
        cfg: &crate::config::modbus::ModbusConfig,
    ) -> [u16; map::MAP_END] {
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
            d.current = Some(match start(&self.st, req, Instant::now(), Via::Modbus) {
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
