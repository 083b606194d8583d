//! Integrity of PNG and JPEG files before they are decoded: where the image data ends, whether it
//! holds as much data as its header promises, and how many bytes follow the end.
//!
//! OpenCV's decoders (libpng, libjpeg) fill missing rows with grey and only *print* a warning for a
//! JPEG whose entropy-coded data ends early ("premature end of data segment") or holds data the
//! header does not account for ("extraneous bytes before marker"); a service cannot see those
//! warnings. So the checks are made here, in linear time and without allocating per pixel:
//!
//! - **PNG**: the chunk chain from the signature to `IEND` (lengths, ASCII chunk types). CRCs and the
//!   zlib stream are checked by the decoders themselves (an error there is `CORRUPT_IMAGE`).
//! - **JPEG**: the marker chain to `EOI`; for baseline and extended-sequential Huffman scans
//!   (SOF0/SOF1, what cameras produce) every MCU's Huffman codes are walked without dequantising or
//!   transforming, so a scan that ends before its last MCU (cut file, a header that claims more rows
//!   than the data holds) or runs on past it is found exactly as libjpeg would warn about it.
//!   Progressive and arithmetic-coded files get the marker-chain check only.
//!
//! Bytes after the end (`IEND`, `EOI`) are allowed and reported, not an error.

/// The verdict on one file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Integrity {
    /// Bytes after the end of the image data (after `IEND` / `EOI`).
    pub trailing_bytes: usize,
    /// Why the data is damaged, when it is (the decoder would fill or guess pixels).
    pub damage: Option<Damage>,
}

/// A damaged file: its class and a sentence for the answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The data ends before the image does (`TRUNCATED_IMAGE`); otherwise corrupt (`CORRUPT_IMAGE`).
    pub truncated: bool,
    pub reason: String,
}

impl Integrity {
    fn damaged(truncated: bool, reason: impl Into<String>) -> Self {
        Integrity {
            trailing_bytes: 0,
            damage: Some(Damage {
                truncated,
                reason: reason.into(),
            }),
        }
    }
}

/// Extraneous entropy-coded bytes at the end of a scan tolerated as a note (some encoders pad);
/// more mean the header and the data disagree.
pub const EXTRANEOUS_TOLERATED_BYTES: usize = 16;

/// Most chunks / markers walked before the file is called corrupt (real files have tens).
const MAX_SEGMENTS: usize = 100_000;

/// PNG: walks the chunk chain to `IEND`.
pub fn png(b: &[u8]) -> Integrity {
    let mut i = 8;
    for _ in 0..MAX_SEGMENTS {
        let (Some(len), Some(ty)) = (b.get(i..i + 4), b.get(i + 4..i + 8)) else {
            return Integrity::damaged(true, "PNG data ends before the IEND chunk");
        };
        let len = u32::from_be_bytes([len[0], len[1], len[2], len[3]]) as usize;
        // Chunk types are four ASCII letters, the third upper case (the reserved bit, PNG §5.4).
        if !ty.iter().all(u8::is_ascii_alphabetic) || !ty[2].is_ascii_uppercase() || len > 0x7FFF_FFFF {
            return Integrity::damaged(false, format!("PNG chunk at byte {i} is not a chunk"));
        }
        let end = i.saturating_add(12).saturating_add(len);
        if end > b.len() {
            return Integrity::damaged(
                true,
                format!(
                    "PNG chunk `{}` at byte {i} runs past the end of the data",
                    String::from_utf8_lossy(ty)
                ),
            );
        }
        if ty == b"IEND" {
            return Integrity {
                trailing_bytes: b.len() - end,
                damage: None,
            };
        }
        i = end;
    }
    Integrity::damaged(false, "PNG has too many chunks")
}

/// One Huffman table in canonical form (ITU T.81 Annex C / F.2.2.3) with a 9-bit lookup.
struct Huffman {
    /// Per code length 1..=16: largest code of that length (-1 when none), first code, value index.
    maxcode: [i32; 18],
    mincode: [i32; 17],
    valptr: [usize; 17],
    values: Vec<u8>,
    /// (length, value) for every 9-bit prefix whose code is ≤ 9 bits; length 0 otherwise.
    lut: Vec<(u8, u8)>,
}

const LUT_BITS: u32 = 9;

impl Huffman {
    fn new(counts: &[u8; 16], values: Vec<u8>) -> Option<Huffman> {
        let mut maxcode = [-1i32; 18];
        let mut mincode = [0i32; 17];
        let mut valptr = [0usize; 17];
        let mut lut = vec![(0u8, 0u8); 1 << LUT_BITS];
        let (mut code, mut k) = (0i32, 0usize);
        for len in 1..=16usize {
            let n = counts[len - 1] as usize;
            valptr[len] = k;
            mincode[len] = code;
            for _ in 0..n {
                let v = *values.get(k)?;
                if len as u32 <= LUT_BITS {
                    let shift = LUT_BITS - len as u32;
                    let base = (code as usize) << shift;
                    for e in lut.get_mut(base..base + (1 << shift))? {
                        *e = (len as u8, v);
                    }
                }
                code += 1;
                k += 1;
            }
            if n > 0 {
                maxcode[len] = code - 1;
            }
            if code > (1 << len) {
                return None;
            }
            code <<= 1;
        }
        maxcode[17] = i32::MAX;
        Some(Huffman {
            maxcode,
            mincode,
            valptr,
            values,
            lut,
        })
    }
}

/// Why a scan walk stopped.
enum Stop {
    /// The data ran out (a marker or the end of the file) before the scan's last MCU.
    Premature,
    /// A bit pattern that is no code of the table, or a bad restart marker.
    Corrupt(String),
}

/// Reads entropy-coded bits: `FF 00` is a data `FF`, `FF FF…` fill, any other `FF xx` a marker.
struct Bits<'a> {
    b: &'a [u8],
    pos: usize,
    acc: u64,
    n: u32,
    /// Stopped at a marker (or the end of the data).
    stopped: bool,
}

impl<'a> Bits<'a> {
    fn fill(&mut self) {
        while self.n <= 56 && !self.stopped {
            let Some(&byte) = self.b.get(self.pos) else {
                self.stopped = true;
                break;
            };
            if byte == 0xFF {
                match self.b.get(self.pos + 1) {
                    Some(0x00) => self.pos += 2,
                    Some(0xFF) => {
                        self.pos += 1;
                        continue;
                    }
                    _ => {
                        self.stopped = true;
                        break;
                    }
                }
            } else {
                self.pos += 1;
            }
            self.acc |= (byte as u64) << (56 - self.n);
            self.n += 8;
        }
    }

    fn skip(&mut self, k: u32) -> Result<(), Stop> {
        if k == 0 {
            return Ok(());
        }
        if self.n < k {
            self.fill();
            if self.n < k {
                return Err(Stop::Premature);
            }
        }
        self.acc <<= k;
        self.n -= k;
        Ok(())
    }

    fn decode(&mut self, h: &Huffman) -> Result<u8, Stop> {
        if self.n < 16 {
            self.fill();
        }
        let (len, v) = h.lut[(self.acc >> (64 - LUT_BITS)) as usize];
        if len > 0 {
            if len as u32 > self.n {
                return Err(Stop::Premature);
            }
            self.acc <<= len;
            self.n -= len as u32;
            return Ok(v);
        }
        let mut len = LUT_BITS as usize + 1;
        loop {
            if len > 16 {
                return Err(Stop::Corrupt("a bit pattern that is no Huffman code".into()));
            }
            if len as u32 > self.n {
                return Err(Stop::Premature);
            }
            let code = (self.acc >> (64 - len)) as i32;
            if h.maxcode[len] >= 0 && code <= h.maxcode[len] {
                let idx = h.valptr[len] + (code - h.mincode[len]) as usize;
                self.acc <<= len;
                self.n -= len as u32;
                return h
                    .values
                    .get(idx)
                    .copied()
                    .ok_or_else(|| Stop::Corrupt("a Huffman value out of its table".into()));
            }
            len += 1;
        }
    }

    /// Drops the partial byte (and every buffered byte) and returns how many whole bytes were
    /// buffered but not used.
    fn align(&mut self) -> usize {
        let unused = (self.n / 8) as usize;
        self.acc = 0;
        self.n = 0;
        unused
    }
}

#[derive(Clone, Copy)]
struct Component {
    id: u8,
    h: usize,
    v: usize,
}

struct Frame {
    width: usize,
    height: usize,
    components: Vec<Component>,
    /// Baseline / extended sequential Huffman: MCUs are walked.
    walk: bool,
}

/// JPEG: the marker chain to `EOI`, and for sequential Huffman scans every MCU's codes.
pub fn jpeg(b: &[u8]) -> Integrity {
    let mut i = 2;
    let mut tables = Tables {
        frame: None,
        dc: [None, None, None, None],
        ac: [None, None, None, None],
        restart: 0,
    };
    for _ in 0..MAX_SEGMENTS {
        // Fill bytes before a marker are allowed.
        while b.get(i) == Some(&0xFF) && b.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        let (Some(&ff), Some(&m)) = (b.get(i), b.get(i + 1)) else {
            return Integrity::damaged(true, "JPEG data ends before the EOI marker");
        };
        if ff != 0xFF {
            return Integrity::damaged(false, format!("JPEG: no marker at byte {i}"));
        }
        if m == 0xD9 {
            return Integrity {
                trailing_bytes: b.len() - (i + 2),
                damage: None,
            };
        }
        if (0xD0..=0xD7).contains(&m) || m == 0x01 {
            i += 2;
            continue;
        }
        let Some(len) = b
            .get(i + 2..i + 4)
            .map(|s| u16::from_be_bytes([s[0], s[1]]) as usize)
        else {
            return Integrity::damaged(true, "JPEG data ends inside a marker");
        };
        let seg_end = i + 2 + len;
        if len < 2 || seg_end > b.len() {
            return Integrity::damaged(
                true,
                format!("JPEG segment at byte {i} runs past the end of the data"),
            );
        }
        i = match tables.segment(m, &b[i + 4..seg_end], b, seg_end) {
            Ok(next) => next,
            Err(verdict) => return verdict,
        };
    }
    Integrity::damaged(false, "JPEG has too many segments")
}

/// What a JPEG's segments have set so far: the frame header, the Huffman tables and the restart
/// interval.
struct Tables {
    frame: Option<Frame>,
    dc: [Option<Huffman>; 4],
    ac: [Option<Huffman>; 4],
    restart: usize,
}

impl Tables {
    /// Reads one segment (marker `m`, its payload `seg`, ending at `seg_end` in `b`): where the next
    /// marker is, or the verdict when the file is damaged.
    fn segment(&mut self, m: u8, seg: &[u8], b: &[u8], seg_end: usize) -> Result<usize, Integrity> {
        match m {
            0xC0..=0xCF if ![0xC4, 0xC8, 0xCC].contains(&m) => {
                let Some(f) = parse_frame(seg, m) else {
                    return Err(Integrity::damaged(false, "JPEG frame header is malformed"));
                };
                self.frame = Some(f);
            }
            0xC4 if !parse_dht(seg, &mut self.dc, &mut self.ac) => {
                return Err(Integrity::damaged(false, "JPEG Huffman table is malformed"));
            }
            0xDD if seg.len() < 2 => {
                return Err(Integrity::damaged(false, "JPEG restart interval is malformed"));
            }
            0xDD => self.restart = u16::from_be_bytes([seg[0], seg[1]]) as usize,
            0xDA => return self.scan(seg, b, seg_end),
            _ => {}
        }
        Ok(seg_end)
    }

    /// Walks (or skips) the entropy-coded data of the scan whose header is `sos`, starting at
    /// `data_start` in `b`: where the marker after it is, or the verdict when the scan is damaged.
    fn scan(&self, sos: &[u8], b: &[u8], data_start: usize) -> Result<usize, Integrity> {
        let Some(f) = self.frame.as_ref() else {
            return Err(Integrity::damaged(false, "JPEG scan before its frame header"));
        };
        let walked = if f.walk {
            walk_scan(f, sos, &b[data_start..], &self.dc, &self.ac, self.restart)
        } else {
            Ok(skip_scan(&b[data_start..]))
        };
        match walked {
            Ok((used, extraneous)) => {
                if extraneous > EXTRANEOUS_TOLERATED_BYTES {
                    return Err(Integrity::damaged(
                        false,
                        format!(
                            "JPEG scan holds {extraneous} bytes more than its header's {}×{} image needs",
                            f.width, f.height
                        ),
                    ));
                }
                Ok(data_start + used)
            }
            Err(Stop::Premature) => Err(Integrity::damaged(
                true,
                format!(
                    "JPEG data ends before its header's {}×{} image does (cut file, or a header claiming more than the data holds)",
                    f.width, f.height
                ),
            )),
            Err(Stop::Corrupt(r)) => Err(Integrity::damaged(false, format!("JPEG scan: {r}"))),
        }
    }
}

fn parse_frame(seg: &[u8], marker: u8) -> Option<Frame> {
    let height = u16::from_be_bytes([*seg.get(1)?, *seg.get(2)?]) as usize;
    let width = u16::from_be_bytes([*seg.get(3)?, *seg.get(4)?]) as usize;
    let n = *seg.get(5)? as usize;
    let mut components = Vec::with_capacity(n);
    for k in 0..n {
        let c = seg.get(6 + 3 * k..9 + 3 * k)?;
        let (h, v) = ((c[1] >> 4) as usize, (c[1] & 15) as usize);
        if !(1..=4).contains(&h) || !(1..=4).contains(&v) {
            return None;
        }
        components.push(Component { id: c[0], h, v });
    }
    if n == 0 || width == 0 {
        return None;
    }
    // Height 0 (DNL-defined) cannot be walked; baseline and extended sequential Huffman can.
    let walk = matches!(marker, 0xC0 | 0xC1) && height > 0;
    Some(Frame {
        width,
        height,
        components,
        walk,
    })
}

fn parse_dht(seg: &[u8], dc: &mut [Option<Huffman>; 4], ac: &mut [Option<Huffman>; 4]) -> bool {
    let mut i = 0;
    while i < seg.len() {
        let tc_th = seg[i];
        let (class, id) = ((tc_th >> 4) as usize, (tc_th & 15) as usize);
        let Some(counts) = seg.get(i + 1..i + 17) else {
            return false;
        };
        let mut c = [0u8; 16];
        c.copy_from_slice(counts);
        let total: usize = c.iter().map(|&x| x as usize).sum();
        let Some(values) = seg.get(i + 17..i + 17 + total) else {
            return false;
        };
        let Some(h) = Huffman::new(&c, values.to_vec()) else {
            return false;
        };
        match (class, id) {
            (0, 0..=3) => dc[id] = Some(h),
            (1, 0..=3) => ac[id] = Some(h),
            _ => return false,
        }
        i += 17 + total;
    }
    true
}

/// Entropy-coded bytes up to the next marker that is not a restart marker: (bytes used, 0).
fn skip_scan(d: &[u8]) -> (usize, usize) {
    let mut i = 0;
    while i + 1 < d.len() {
        if d[i] == 0xFF && d[i + 1] != 0x00 && d[i + 1] != 0xFF && !(0xD0..=0xD7).contains(&d[i + 1]) {
            return (i, 0);
        }
        i += 1;
    }
    (d.len(), 0)
}

/// Walks every MCU of one sequential Huffman scan: (bytes of `d` used up to the marker that follows,
/// extraneous bytes before that marker).
fn walk_scan(
    f: &Frame,
    sos: &[u8],
    d: &[u8],
    dc: &[Option<Huffman>; 4],
    ac: &[Option<Huffman>; 4],
    restart: usize,
) -> Result<(usize, usize), Stop> {
    let plan = scan_plan(f, sos, dc, ac)?;
    let mut bits = Bits {
        b: d,
        pos: 0,
        acc: 0,
        n: 0,
        stopped: false,
    };
    let mut next_rst = 0u8;
    for m in 0..plan.mcus {
        if restart > 0 && m > 0 && m % restart == 0 {
            next_restart(&mut bits, d, next_rst)?;
            next_rst = (next_rst + 1) & 7;
        }
        for &(blocks, dct, act) in &plan.components {
            for _ in 0..blocks {
                walk_block(&mut bits, dct, act)?;
            }
        }
    }
    let unused = bits.align();
    let (p, skipped) = to_marker(d, bits.pos);
    if p >= d.len() {
        return Err(Stop::Premature);
    }
    Ok((p, unused + skipped))
}

/// A scan's components as its MCUs hold them — (blocks per MCU, DC table, AC table) — and its MCU
/// count.
struct ScanPlan<'a> {
    components: Vec<(usize, &'a Huffman, &'a Huffman)>,
    mcus: usize,
}

/// The plan of the scan whose header is `sos`, from the frame and the tables defined so far.
fn scan_plan<'a>(
    f: &Frame,
    sos: &[u8],
    dc: &'a [Option<Huffman>; 4],
    ac: &'a [Option<Huffman>; 4],
) -> Result<ScanPlan<'a>, Stop> {
    let corrupt = |s: &str| Stop::Corrupt(s.to_string());
    let ns = *sos.first().ok_or_else(|| corrupt("empty scan header"))? as usize;
    let hmax = f.components.iter().map(|c| c.h).max().unwrap_or(1);
    let vmax = f.components.iter().map(|c| c.v).max().unwrap_or(1);
    // (blocks per MCU of this component, dc table, ac table)
    let mut plan: Vec<(usize, &Huffman, &Huffman)> = Vec::with_capacity(ns);
    let mut single = None;
    for k in 0..ns {
        let s = sos
            .get(1 + 2 * k..3 + 2 * k)
            .ok_or_else(|| corrupt("short scan header"))?;
        let c = f
            .components
            .iter()
            .find(|c| c.id == s[0])
            .ok_or_else(|| corrupt("scan names a component the frame lacks"))?;
        let (td, ta) = ((s[1] >> 4) as usize, (s[1] & 15) as usize);
        let dct = dc
            .get(td)
            .and_then(Option::as_ref)
            .ok_or_else(|| corrupt("scan uses an undefined DC table"))?;
        let act = ac
            .get(ta)
            .and_then(Option::as_ref)
            .ok_or_else(|| corrupt("scan uses an undefined AC table"))?;
        let blocks = if ns == 1 { 1 } else { c.h * c.v };
        plan.push((blocks, dct, act));
        single = Some(*c);
    }
    if plan.is_empty() {
        return Err(corrupt("scan with no components"));
    }
    let mcus = if ns == 1 {
        // A non-interleaved scan: one block per MCU over the component's own size.
        let c = single.ok_or_else(|| corrupt("scan with no components"))?;
        let cw = (f.width * c.h).div_ceil(hmax);
        let ch = (f.height * c.v).div_ceil(vmax);
        cw.div_ceil(8) * ch.div_ceil(8)
    } else {
        f.width.div_ceil(8 * hmax) * f.height.div_ceil(8 * vmax)
    };
    Ok(ScanPlan {
        components: plan,
        mcus,
    })
}

/// Steps over the restart marker due next (`RST` + `next_rst`), which must follow the last MCU's
/// data with at most [`EXTRANEOUS_TOLERATED_BYTES`] unused bytes between.
fn next_restart(bits: &mut Bits, d: &[u8], next_rst: u8) -> Result<(), Stop> {
    let corrupt = |s: &str| Stop::Corrupt(s.to_string());
    let unused = bits.align();
    let (q, skipped) = to_marker(d, bits.pos);
    if unused + skipped > EXTRANEOUS_TOLERATED_BYTES {
        return Err(corrupt("data before a restart marker that no MCU uses"));
    }
    match d.get(q + 1) {
        Some(&r) if r == 0xD0 + next_rst => {}
        Some(r) if (0xD0..=0xD7).contains(r) => return Err(corrupt("restart markers out of sequence")),
        // Another marker, or the end of the data, where the restart marker should be.
        _ => return Err(Stop::Premature),
    }
    bits.pos = q + 2;
    bits.stopped = false;
    Ok(())
}

/// Walks one block's codes: the DC difference, then the AC run/size codes to the end of the block.
fn walk_block(bits: &mut Bits, dct: &Huffman, act: &Huffman) -> Result<(), Stop> {
    let s = bits.decode(dct)?;
    if s > 16 {
        return Err(Stop::Corrupt("a DC difference category above 16".to_string()));
    }
    bits.skip(s as u32)?;
    let mut k = 1;
    while k < 64 {
        let rs = bits.decode(act)?;
        let (r, s) = ((rs >> 4) as usize, (rs & 15) as u32);
        if s == 0 {
            if r != 15 {
                break;
            }
            k += 16;
        } else {
            k += r;
            bits.skip(s)?;
            k += 1;
        }
    }
    if k > 64 {
        return Err(Stop::Corrupt(
            "a block with more than 64 coefficients".to_string(),
        ));
    }
    Ok(())
}

/// The next marker at or after `p` (its `FF`; `d.len()` when none) and how many data bytes lie before
/// it (a stuffed `FF 00` is one byte; fill `FF`s are none).
fn to_marker(d: &[u8], mut p: usize) -> (usize, usize) {
    let mut count = 0;
    while p < d.len() {
        if d[p] == 0xFF {
            match d.get(p + 1) {
                Some(0x00) => {
                    p += 2;
                    count += 1;
                }
                Some(0xFF) => p += 1,
                Some(_) => return (p, count),
                None => return (d.len(), count),
            }
        } else {
            p += 1;
            count += 1;
        }
    }
    (d.len(), count)
}
