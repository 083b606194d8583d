//! `[modbus]`: the Modbus TCP server of `workcell serve` (the PLC pick flow on registers; the map is
//! `modbus::map`). Loopback by default, bound and allowed; the encodings PLCs differ in: IEEE-754
//! float32 in two registers or scaled int32, either word order.

use super::{CellError, KeyErr};
use serde::Deserialize;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};

/// The default bind address (loopback; 502 is the standard port but needs root).
pub const DEFAULT_BIND: &str = "127.0.0.1:5020";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawModbus {
    pub bind: Option<String>,
    pub unit_id: Option<u16>,
    pub register_base: Option<u32>,
    pub camera: Option<String>,
    /// `float32` (default) or `int32`.
    pub encoding: Option<String>,
    /// `ABCD` (default: high word first, Modbus' big-endian) or `CDAB` (low word first).
    pub word_order: Option<String>,
    /// int32 scaling: one count is this many mm (lengths, speeds per s), degrees (revolute joints,
    /// KUKA/FANUC angles), orientation units (ABB quaternion, UR rotation vector in rad) and newtons.
    pub mm_per_count: Option<f64>,
    pub deg_per_count: Option<f64>,
    pub orientation_per_count: Option<f64>,
    pub n_per_count: Option<f64>,
    /// The client addresses served: addresses and CIDR prefixes, IPv4 or IPv6.
    pub allow: Option<Vec<String>>,
}

/// One `allow` entry: the clients whose address has `addr`'s first `bits` bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientNet {
    pub addr: IpAddr,
    pub bits: u8,
}

impl ClientNet {
    /// Whether `ip` is in this net (an IPv4-mapped IPv6 address, as a dual-stack socket reports an
    /// IPv4 client, counts as that IPv4 address).
    pub fn contains(&self, ip: IpAddr) -> bool {
        let (net, ip, width) = match (self.addr, ip.to_canonical()) {
            (IpAddr::V4(n), IpAddr::V4(a)) => (u128::from(u32::from(n)), u128::from(u32::from(a)), 32),
            (IpAddr::V6(n), IpAddr::V6(a)) => (u128::from(n), u128::from(a), 128),
            _ => return false,
        };
        // A shift by the whole width (a /0) leaves nothing to compare: every address matches.
        (net ^ ip).checked_shr(width - u32::from(self.bits)).unwrap_or(0) == 0
    }

    /// `10.0.0.0/8`, `fd00::/8`, or one address (`127.0.0.1`, `::1`: all its bits).
    fn parse(text: &str) -> Option<ClientNet> {
        let (addr, bits) = match text.split_once('/') {
            Some((a, b)) if b.bytes().all(|c| c.is_ascii_digit()) => (a.parse().ok()?, Some(b.parse().ok()?)),
            Some(_) => return None,
            None => (text.parse().ok()?, None),
        };
        let width = if matches!(addr, IpAddr::V4(_)) { 32 } else { 128 };
        match bits.unwrap_or(width) {
            b if b <= width => Some(ClientNet { addr, bits: b }),
            _ => None,
        }
    }
}

/// The clients served without `allow`: loopback (127.0.0.0/8 and ::1).
pub fn default_allow() -> Vec<ClientNet> {
    vec![
        ClientNet {
            addr: IpAddr::V4(Ipv4Addr::new(127, 0, 0, 0)),
            bits: 8,
        },
        ClientNet {
            addr: IpAddr::V6(Ipv6Addr::LOCALHOST),
            bits: 128,
        },
    ]
}

/// How a 32-bit value's two registers are ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WordOrder {
    /// High word first (the Modbus convention, "big-endian").
    Abcd,
    /// Low word first ("word-swapped", as many PLCs and most Schneider/Modicon tools).
    Cdab,
}

/// One count of int32 mode, per quantity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    pub mm: f64,
    pub deg: f64,
    pub orientation: f64,
    pub n: f64,
}

impl Default for Scale {
    fn default() -> Self {
        Scale {
            mm: 0.01,
            deg: 0.001,
            orientation: 0.0001,
            n: 0.1,
        }
    }
}

/// How values are put into registers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Encoding {
    Float32,
    /// Two's-complement int32 counts of `Scale`.
    Int32(Scale),
}

/// The validated `[modbus]` section.
#[derive(Debug, Clone, PartialEq)]
pub struct ModbusConfig {
    pub bind: SocketAddr,
    pub unit_id: u8,
    /// Added to every address of the map (PLCs that count from 1, or maps placed above others).
    pub register_base: u16,
    /// The camera whose frames a trigger picks on; none: the cell's first camera.
    pub camera: Option<String>,
    pub encoding: Encoding,
    pub word_order: WordOrder,
    /// The clients served; a connection from any other address is closed at once.
    pub allow: Vec<ClientNet>,
}

impl ModbusConfig {
    /// Whether a client at `ip` is served.
    pub fn allows(&self, ip: IpAddr) -> bool {
        self.allow.iter().any(|n| n.contains(ip))
    }
}

/// Registers the map spans (command, handshake, result); `register_base` leaves room for them.
pub const MAP_REGISTERS: u32 = 200;

pub(super) fn modbus(raw: &RawModbus, camera_ids: &[&str], at: &KeyErr) -> Result<ModbusConfig, CellError> {
    let bind_text = raw.bind.as_deref().unwrap_or(DEFAULT_BIND);
    let bind: SocketAddr = bind_text.parse().map_err(|_| {
        at.err(
            "modbus.bind",
            format!("`{bind_text}`: an address and port, e.g. 127.0.0.1:5020"),
        )
    })?;
    let unit_id = match raw.unit_id.unwrap_or(1) {
        u @ 0..=247 => u as u8,
        // 248–255 are reserved; 255 is a gateway's "no unit" in Modbus TCP and accepted too.
        255 => 255,
        u => return Err(at.err("modbus.unit_id", format!("0–247 (or 255), got {u}"))),
    };
    let base = raw.register_base.unwrap_or(0);
    if base + MAP_REGISTERS > 65_536 {
        return Err(at.err(
            "modbus.register_base",
            format!(
                "the map needs {MAP_REGISTERS} registers: at most {}, got {base}",
                65_536 - MAP_REGISTERS
            ),
        ));
    }
    if let Some(c) = &raw.camera {
        if !camera_ids.contains(&c.as_str()) {
            return Err(at.err(
                "modbus.camera",
                format!("`{c}` is not one of the cell's [[cameras]]"),
            ));
        }
    }
    let word_order = match raw.word_order.as_deref().unwrap_or("ABCD") {
        "ABCD" | "abcd" => WordOrder::Abcd,
        "CDAB" | "cdab" => WordOrder::Cdab,
        o => return Err(at.err("modbus.word_order", format!("`ABCD` or `CDAB`, got `{o}`"))),
    };
    let scale_keys = [
        ("modbus.mm_per_count", raw.mm_per_count),
        ("modbus.deg_per_count", raw.deg_per_count),
        ("modbus.orientation_per_count", raw.orientation_per_count),
        ("modbus.n_per_count", raw.n_per_count),
    ];
    for (k, v) in scale_keys {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0 && v <= 1e3) {
                return Err(at.err(k, format!("a count must be a positive size up to 1000, got {v}")));
            }
        }
    }
    let encoding = match raw.encoding.as_deref().unwrap_or("float32") {
        "float32" => {
            if let Some((k, _)) = scale_keys.iter().find(|(_, v)| v.is_some()) {
                return Err(at.err(k, "scaling is for `encoding = \"int32\"`".into()));
            }
            Encoding::Float32
        }
        "int32" => {
            let d = Scale::default();
            Encoding::Int32(Scale {
                mm: raw.mm_per_count.unwrap_or(d.mm),
                deg: raw.deg_per_count.unwrap_or(d.deg),
                orientation: raw.orientation_per_count.unwrap_or(d.orientation),
                n: raw.n_per_count.unwrap_or(d.n),
            })
        }
        e => return Err(at.err("modbus.encoding", format!("`float32` or `int32`, got `{e}`"))),
    };
    Ok(ModbusConfig {
        allow: allow(raw.allow.as_deref(), at)?,
        bind,
        unit_id,
        register_base: base as u16,
        camera: raw.camera.clone(),
        encoding,
        word_order,
    })
}

/// `allow`, each entry an address or a CIDR prefix; none given: loopback.
fn allow(raw: Option<&[String]>, at: &KeyErr) -> Result<Vec<ClientNet>, CellError> {
    let Some(entries) = raw else {
        return Ok(default_allow());
    };
    if entries.is_empty() {
        return Err(at.err(
            "modbus.allow",
            "at least one address or prefix (`0.0.0.0/0` and `::/0` allow every client)".into(),
        ));
    }
    entries
        .iter()
        .map(|e| {
            ClientNet::parse(e.trim()).ok_or_else(|| {
                at.err(
                    "modbus.allow",
                    format!("`{e}`: an IPv4 or IPv6 address or a CIDR prefix, e.g. 10.0.0.0/8 or fd00::/8"),
                )
            })
        })
        .collect()
}
