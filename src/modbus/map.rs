//! The Modbus register map of the PLC pick flow (`[modbus]` in the cell; the server is
//! the module above). Offsets are from the cell's `register_base`; every value of two registers is an
//! IEEE-754 float32 or a scaled int32 in the configured word order. The README has the table.
//!
//! Command (the PLC writes; function 06 or 16): `TRIGGER` (write 1 to start a pick with the block as
//! it then stands; the server clears it when it takes the command), `SEQ` (1–65535), `TARGET` (0 the
//! best; 1–999 the cell's n-th library part; 1000 + ID the tag ID), `JOINTS_VALID` (1: the current
//! joints follow), `CURRENT_JOINTS` j1…j7 (revolute deg, prismatic mm).
//! Handshake (read-only): `ECHO_SEQ` (the seq whose result the result block holds), `STATE` (bit 0
//! ready, bit 1 busy, bit 2 done, bit 3 error), `STATUS` (0 OK, else the numeric code, as `st` of
//! `/v1/plc/pick`), `BUSY_SEQ`. Result (read-only): joints j1…j7, x/y/z of the TCP at the grasp in the
//! base (mm), orientation o1…o4 in the cell's vendor format, the approach (mm), gripper width (mm),
//! force (N), speed (mm/s), frame age (ms, one register) and candidates (one register).

use crate::api::joints_value;
use crate::api::{Flat, Layout};
use crate::config::modbus::{Encoding, ModbusConfig, WordOrder};
use crate::config::Cell;
use crate::error::ErrorCode;
use serde_json::Value;

pub const TRIGGER: usize = 0;
pub const SEQ: usize = 1;
pub const TARGET: usize = 2;
pub const JOINTS_VALID: usize = 3;
pub const CURRENT_JOINTS: usize = 4;
/// Joints the map has room for.
pub const MAX_JOINTS: usize = 7;
/// The command block is `0..COMMAND_END` (writable).
pub const COMMAND_END: usize = CURRENT_JOINTS + 2 * MAX_JOINTS;
pub const ECHO_SEQ: usize = 20;
pub const STATE: usize = 21;
pub const STATUS: usize = 22;
pub const BUSY_SEQ: usize = 23;
pub const JOINTS: usize = 30;
pub const XYZ: usize = JOINTS + 2 * MAX_JOINTS;
pub const ORIENTATION: usize = XYZ + 6;
pub const APPROACH: usize = ORIENTATION + 8;
pub const GRIP_WIDTH: usize = APPROACH + 2;
pub const GRIP_FORCE: usize = GRIP_WIDTH + 2;
pub const GRIP_SPEED: usize = GRIP_FORCE + 2;
pub const FRAME_AGE: usize = GRIP_SPEED + 2;
pub const CANDIDATES: usize = FRAME_AGE + 1;
/// Registers of the map: `0..MAP_END`.
pub const MAP_END: usize = CANDIDATES + 1;

// The blocks do not overlap and the map fits the room `register_base` leaves (checked at compile time;
// the README's table is this layout: 68 registers).
const _: () = assert!(
    COMMAND_END <= ECHO_SEQ
        && BUSY_SEQ < JOINTS
        && MAP_END == 68
        && MAP_END as u32 <= crate::config::modbus::MAP_REGISTERS
);

pub const STATE_READY: u16 = 1;
pub const STATE_BUSY: u16 = 2;
pub const STATE_DONE: u16 = 4;
pub const STATE_ERROR: u16 = 8;

/// `TARGET` values from here on name a tag id.
pub const TAG_TARGETS: u16 = 1000;

/// What a value measures: it decides the int32 scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Mm,
    Deg,
    /// ABB quaternion components, UR rotation vector (rad).
    Orientation,
    N,
}

/// Values ↔ register pairs for one cell's `[modbus]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Codec {
    pub encoding: Encoding,
    pub order: WordOrder,
}

impl Codec {
    pub fn of(cfg: &ModbusConfig) -> Codec {
        Codec {
            encoding: cfg.encoding,
            order: cfg.word_order,
        }
    }

    fn words(&self, bits: u32) -> [u16; 2] {
        let (hi, lo) = ((bits >> 16) as u16, bits as u16);
        match self.order {
            WordOrder::Abcd => [hi, lo],
            WordOrder::Cdab => [lo, hi],
        }
    }

    fn bits(&self, w: [u16; 2]) -> u32 {
        let (hi, lo) = match self.order {
            WordOrder::Abcd => (w[0], w[1]),
            WordOrder::Cdab => (w[1], w[0]),
        };
        (u32::from(hi) << 16) | u32::from(lo)
    }

    /// `v` as two registers: float32, or int32 counts (rounded, saturating).
    pub fn encode(&self, v: f64, q: Quantity) -> [u16; 2] {
        match self.encoding {
            Encoding::Float32 => self.words((v as f32).to_bits()),
            Encoding::Int32(s) => {
                let unit = match q {
                    Quantity::Mm => s.mm,
                    Quantity::Deg => s.deg,
                    Quantity::Orientation => s.orientation,
                    Quantity::N => s.n,
                };
                // `as` saturates (NaN → 0).
                let counts = (v / unit).round() as i32;
                self.words(counts as u32)
            }
        }
    }

    /// Two registers as a value (the inverse of [`Codec::encode`]).
    pub fn decode(&self, w: [u16; 2], q: Quantity) -> f64 {
        let bits = self.bits(w);
        match self.encoding {
            Encoding::Float32 => f64::from(f32::from_bits(bits)),
            Encoding::Int32(s) => {
                let unit = match q {
                    Quantity::Mm => s.mm,
                    Quantity::Deg => s.deg,
                    Quantity::Orientation => s.orientation,
                    Quantity::N => s.n,
                };
                f64::from(bits as i32) * unit
            }
        }
    }
}

/// What the handshake block reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Handshake {
    /// The seq whose answer is in the result block (0: none yet).
    pub echo_seq: u16,
    pub ready: bool,
    /// The seq being picked now (0: none).
    pub busy_seq: u16,
    /// The answer's `st` (0 OK).
    pub status: u16,
}

fn joint_quantity(layout: &Layout, i: usize) -> Quantity {
    if layout.prismatic().get(i).copied().unwrap_or(false) {
        Quantity::Mm
    } else {
        Quantity::Deg
    }
}

/// Fills the handshake and result blocks of `regs` (a whole map, `MAP_END` long) from `h` and the
/// answer of `h.echo_seq` (none: zeros).
pub fn fill(regs: &mut [u16], h: Handshake, answer: Option<&Flat>, layout: &Layout, codec: &Codec) {
    let mut state = 0;
    if h.ready {
        state |= STATE_READY;
    }
    if h.busy_seq != 0 {
        state |= STATE_BUSY;
    }
    if h.echo_seq != 0 && answer.is_some() {
        state |= STATE_DONE;
        if h.status != 0 {
            state |= STATE_ERROR;
        }
    }
    regs[ECHO_SEQ] = h.echo_seq;
    regs[STATE] = state;
    regs[STATUS] = h.status;
    regs[BUSY_SEQ] = h.busy_seq;
    regs[JOINTS..MAP_END].fill(0);
    let Some(f) = answer else { return };
    let mut put = |at: usize, v: f64, q: Quantity| {
        regs[at..at + 2].copy_from_slice(&codec.encode(v, q));
    };
    for (i, q) in f.joints.iter().take(MAX_JOINTS).enumerate() {
        put(JOINTS + 2 * i, *q, joint_quantity(layout, i));
    }
    for (i, v) in f.xyz_mm.iter().enumerate() {
        put(XYZ + 2 * i, *v, Quantity::Mm);
    }
    let oq = if layout.orientation_in_degrees() {
        Quantity::Deg
    } else {
        Quantity::Orientation
    };
    for (i, v) in f.orientation.iter().take(4).enumerate() {
        put(ORIENTATION + 2 * i, *v, oq);
    }
    put(APPROACH, f.approach_mm, Quantity::Mm);
    put(GRIP_WIDTH, f.grip_width_mm, Quantity::Mm);
    put(GRIP_FORCE, f.grip_force_n, Quantity::N);
    put(GRIP_SPEED, f.grip_speed_mm_s, Quantity::Mm);
    regs[FRAME_AGE] = f.frame_age_ms.min(u64::from(u16::MAX)) as u16;
    regs[CANDIDATES] = f.n_candidates.min(usize::from(u16::MAX)) as u16;
}

/// The command in the block `regs[..COMMAND_END]`: the PLC request it makes (camera from the cell's
/// `[modbus]`), or the reason it is not one (`BAD_ARGUMENT`, `UNKNOWN_TARGET`).
pub fn command(
    regs: &[u16],
    cell: &Cell,
    cfg: &ModbusConfig,
) -> Result<crate::api::PlcRequest, crate::api::Error> {
    let codec = Codec::of(cfg);
    let seq = regs[SEQ];
    if seq == 0 {
        return Err(crate::api::Error::new(
            ErrorCode::BadArgument,
            "seq must be 1–65535",
        ));
    }
    let target = match regs[TARGET] {
        0 => None,
        n if n >= TAG_TARGETS => Some(format!("tag:{}", n - TAG_TARGETS)),
        n => match cell.parts.parts.get(usize::from(n) - 1) {
            Some(p) => Some(p.name.clone()),
            None => {
                return Err(crate::api::Error::new(
                    ErrorCode::UnknownTarget,
                    format!("target {n}: the cell has {} parts", cell.parts.parts.len()),
                ))
            }
        },
    };
    let current_deg = match regs[JOINTS_VALID] {
        0 => None,
        1 => {
            let layout = Layout::of(cell);
            let n = layout.prismatic().len().min(MAX_JOINTS);
            let q: Vec<Value> = (0..n)
                .map(|i| {
                    let at = CURRENT_JOINTS + 2 * i;
                    let quantity = joint_quantity(&layout, i);
                    let v = codec.decode([regs[at], regs[at + 1]], quantity);
                    // Prismatic joints arrive in mm; the request takes metres.
                    let v = if quantity == Quantity::Mm { v / 1e3 } else { v };
                    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
                })
                .collect();
            let v = Value::Array(q);
            joints_value(&v)?;
            Some(v)
        }
        other => {
            return Err(crate::api::Error::new(
                ErrorCode::BadArgument,
                format!("joints_valid must be 0 or 1, got {other}"),
            ))
        }
    };
    Ok(crate::api::PlcRequest {
        camera: cfg.camera.clone(),
        seq: u64::from(seq),
        target,
        current_deg,
        fresh: false,
    })
}
