//! Guarded image input: the format and size are read from the header before any decoding, so a
//! decompression bomb never allocates; truncated and corrupt data are told apart where the format
//! allows.
//!
//! Colour → grey: OpenCV's `IMREAD_GRAYSCALE`, Y = 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601), not the
//! book's plain channel average (§11.25): it matches what cameras and every OpenCV tool produce.

use super::{decode_grey_unchecked, GreyImage, VisionError};

/// Default largest accepted image: 40 megapixels.
pub const DEFAULT_MAX_PIXELS: u64 = 40_000_000;

/// Image container formats recognised from their magic bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Jpeg,
    Bmp,
    Pnm,
    Tiff,
}

/// What the header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub format: Format,
    pub width: u64,
    pub height: u64,
}

fn be32(b: &[u8], i: usize) -> Option<u32> {
    b.get(i..i + 4)
        .map(|s| u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
}
fn le32(b: &[u8], i: usize) -> Option<u32> {
    b.get(i..i + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}
fn be16(b: &[u8], i: usize) -> Option<u16> {
    b.get(i..i + 2).map(|s| u16::from_be_bytes([s[0], s[1]]))
}

/// Extensions (lower case) of the image files a folder of images is read for: a folder camera's
/// replay, a batch set, a folder of calibration views.
pub const IMAGE_EXTENSIONS: [&str; 8] = ["png", "jpg", "jpeg", "bmp", "pgm", "ppm", "tif", "tiff"];

/// Whether the path's extension (any case) is one of [`IMAGE_EXTENSIONS`].
pub fn is_image_path(path: &std::path::Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// The usual file extension of an encoded image (`bin` when the header is not one of ours): how a
/// recorded or exported image is named.
pub fn extension_of(bytes: &[u8]) -> &'static str {
    match read_header(bytes).map(|h| h.format) {
        Ok(Format::Png) => "png",
        Ok(Format::Jpeg) => "jpg",
        Ok(Format::Bmp) => "bmp",
        Ok(Format::Pnm) => "pgm",
        Ok(Format::Tiff) => "tif",
        _ => "bin",
    }
}

/// Reads format and dimensions from the first bytes.
pub fn read_header(b: &[u8]) -> Result<Header, VisionError> {
    if b.is_empty() {
        return Err(VisionError::EmptyImage);
    }
    let trunc = || VisionError::Truncated;
    if b.starts_with(b"\x89PNG\r\n\x1a\n") {
        let w = be32(b, 16).ok_or_else(trunc)?;
        let h = be32(b, 20).ok_or_else(trunc)?;
        return Ok(Header {
            format: Format::Png,
            width: w as u64,
            height: h as u64,
        });
    }
    if b.starts_with(&[0xFF, 0xD8]) {
        let mut i = 2;
        while i + 4 <= b.len() {
            if b[i] != 0xFF {
                return Err(VisionError::Undecodable);
            }
            let marker = b[i + 1];
            if marker == 0xFF {
                i += 1;
                continue;
            }
            let len = be16(b, i + 2).ok_or_else(trunc)? as usize;
            let is_sof = (0xC0..=0xCF).contains(&marker) && ![0xC4, 0xC8, 0xCC].contains(&marker);
            if is_sof {
                let h = be16(b, i + 5).ok_or_else(trunc)?;
                let w = be16(b, i + 7).ok_or_else(trunc)?;
                return Ok(Header {
                    format: Format::Jpeg,
                    width: w as u64,
                    height: h as u64,
                });
            }
            if len < 2 {
                return Err(VisionError::Undecodable);
            }
            i += 2 + len;
        }
        return Err(trunc());
    }
    if b.starts_with(b"BM") {
        let w = le32(b, 18).ok_or_else(trunc)? as i32;
        let h = le32(b, 22).ok_or_else(trunc)? as i32;
        return Ok(Header {
            format: Format::Bmp,
            width: w.unsigned_abs() as u64,
            height: h.unsigned_abs() as u64,
        });
    }
    if b.len() >= 2 && b[0] == b'P' && (b'1'..=b'6').contains(&b[1]) {
        let (w, h, _, _) = pnm_fields(b).ok_or_else(trunc)?;
        return Ok(Header {
            format: Format::Pnm,
            width: w,
            height: h,
        });
    }
    if b.starts_with(b"II*\0") || b.starts_with(b"MM\0*") {
        let (w, h) = tiff_size(b).ok_or_else(trunc)?;
        return Ok(Header {
            format: Format::Tiff,
            width: w,
            height: h,
        });
    }
    Err(VisionError::Unsupported)
}

/// PNM header: (width, height, maxval, offset of pixel data).
fn pnm_fields(b: &[u8]) -> Option<(u64, u64, u64, usize)> {
    let mut fields = Vec::new();
    let mut i = 2;
    let need = if b[1] == b'1' || b[1] == b'4' { 2 } else { 3 };
    while fields.len() < need {
        while i < b.len() && (b[i].is_ascii_whitespace() || b[i] == b'#') {
            if b[i] == b'#' {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            } else {
                i += 1;
            }
        }
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        if start == i {
            return None;
        }
        fields.push(std::str::from_utf8(&b[start..i]).ok()?.parse::<u64>().ok()?);
    }
    let maxval = if need == 3 { fields[2] } else { 1 };
    Some((fields[0], fields[1], maxval, i + 1))
}

fn tiff_size(b: &[u8]) -> Option<(u64, u64)> {
    let le = b[0] == b'I';
    let r16 = |i: usize| {
        b.get(i..i + 2).map(|s| {
            if le {
                u16::from_le_bytes([s[0], s[1]])
            } else {
                u16::from_be_bytes([s[0], s[1]])
            }
        })
    };
    let r32 = |i: usize| {
        b.get(i..i + 4).map(|s| {
            if le {
                u32::from_le_bytes([s[0], s[1], s[2], s[3]])
            } else {
                u32::from_be_bytes([s[0], s[1], s[2], s[3]])
            }
        })
    };
    let ifd = r32(4)? as usize;
    let n = r16(ifd)? as usize;
    let (mut w, mut h) = (None, None);
    for k in 0..n.min(512) {
        let e = ifd + 2 + 12 * k;
        let tag = r16(e)?;
        let ty = r16(e + 2)?;
        let v = if ty == 3 {
            r16(e + 8)? as u64
        } else {
            r32(e + 8)? as u64
        };
        match tag {
            256 => w = Some(v),
            257 => h = Some(v),
            _ => {}
        }
    }
    Some((w?, h?))
}

/// Structural end-of-data checks that tell a truncated file from a corrupt one (BMP, PNM; PNG and
/// JPEG are checked by [`super::integrity`]).
fn looks_truncated(h: &Header, b: &[u8]) -> bool {
    match h.format {
        Format::Bmp => le32(b, 2).is_some_and(|size| (size as usize) > b.len()),
        Format::Pnm => match pnm_fields(b) {
            Some((w, hh, maxval, off)) if b[1] == b'5' || b[1] == b'6' => {
                let ch = if b[1] == b'6' { 3 } else { 1 };
                let bytes = if maxval > 255 { 2 } else { 1 };
                (off as u64).saturating_add(w * hh * ch * bytes) > b.len() as u64
            }
            _ => false,
        },
        Format::Png | Format::Jpeg | Format::Tiff => false,
    }
}

/// What to do with a PNG or JPEG whose data is damaged (ends before the image does, or disagrees
/// with its header): the decoder would fill the missing part with grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DamagedImages {
    /// An error: `TRUNCATED_IMAGE` or `CORRUPT_IMAGE` (400). The default.
    #[default]
    Reject,
    /// Decoded as far as it goes, with a warning; a pick on it is refused (`DAMAGED_IMAGE`).
    Warn,
}

/// A decoded image with what the integrity checks found.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    pub image: GreyImage,
    /// Notes for the answer (trailing bytes, the damage under [`DamagedImages::Warn`]).
    pub warnings: Vec<String>,
    /// Why the data is damaged (only under [`DamagedImages::Warn`]; `Reject` makes it an error).
    pub damage: Option<String>,
}

/// A camera's raw frame (`genicam` sources store mono8 frames as binary PGM, `P5` with maxval
/// 255): the pixels after the header, copied — no codec. None for any other PNM (OpenCV reads
/// those).
pub(crate) fn raw_grey8_pgm(bytes: &[u8]) -> Option<GreyImage> {
    if bytes.get(1) != Some(&b'5') {
        return None;
    }
    let (w, h, maxval, off) = pnm_fields(bytes)?;
    let (w, h) = (usize::try_from(w).ok()?, usize::try_from(h).ok()?);
    let data = bytes.get(off..off.checked_add(w.checked_mul(h)?)?)?;
    (maxval == 255).then(|| GreyImage {
        width: w,
        height: h,
        data: data.to_vec(),
    })
}

/// The fast path for the cameras' usual format, 8-bit greyscale PNG (mono8): the `png` crate (fdeflate)
/// with CRC and Adler-32 checks, ~4× faster than OpenCV's libpng path and bit-identical (PNG is lossless and no
/// colour conversion is involved). Anything else (colour, 16-bit, palette, animation) or any error
/// returns None and takes the OpenCV path, which also classifies the errors.
pub(crate) fn decode_grey8_png(bytes: &[u8]) -> Option<GreyImage> {
    let mut opts = png::DecodeOptions::default();
    opts.set_ignore_crc(false);
    opts.set_ignore_adler32(false);
    let mut dec = png::Decoder::new_with_options(bytes, opts);
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec.read_info().ok()?;
    let info = reader.info();
    if info.color_type != png::ColorType::Grayscale
        || info.bit_depth != png::BitDepth::Eight
        || info.animation_control.is_some()
    {
        return None;
    }
    let (width, height) = (info.width as usize, info.height as usize);
    let mut data = vec![0u8; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut data).ok()?;
    data.truncate(frame.buffer_size());
    (data.len() == width * height).then_some(GreyImage { width, height, data })
}

/// Decodes bytes to grey after checking the header: empty, unsupported, zero-sized, too large,
/// truncated and corrupt inputs each get their own error; damaged PNG/JPEG data is an error, bytes
/// after the end are ignored.
pub fn decode_checked(bytes: &[u8], max_pixels: u64) -> Result<GreyImage, VisionError> {
    decode_inspected(bytes, max_pixels, DamagedImages::Reject).map(|d| d.image)
}

/// [`decode_checked`] with the damage policy, keeping the notes for the answer.
pub fn decode_inspected(
    bytes: &[u8],
    max_pixels: u64,
    damaged: DamagedImages,
) -> Result<Decoded, VisionError> {
    let h = read_header(bytes)?;
    if h.width == 0 || h.height == 0 {
        return Err(VisionError::ZeroSize {
            width: h.width,
            height: h.height,
        });
    }
    let pixels = h.width.saturating_mul(h.height);
    if pixels > max_pixels || h.width > i32::MAX as u64 || h.height > i32::MAX as u64 {
        return Err(VisionError::TooLarge {
            width: h.width,
            height: h.height,
            max_pixels,
        });
    }
    if looks_truncated(&h, bytes) {
        return Err(VisionError::Truncated);
    }
    let integrity = match h.format {
        Format::Png => Some(super::integrity::png(bytes)),
        Format::Jpeg => Some(super::integrity::jpeg(bytes)),
        _ => None,
    };
    let mut warnings = Vec::new();
    let mut damage = None;
    if let Some(i) = integrity {
        if i.trailing_bytes > 0 {
            warnings.push(format!(
                "{} bytes after the end of the image data ignored",
                i.trailing_bytes
            ));
        }
        if let Some(d) = i.damage {
            match damaged {
                DamagedImages::Reject if d.truncated => return Err(VisionError::TruncatedAt(d.reason)),
                DamagedImages::Reject => return Err(VisionError::Damaged(d.reason)),
                DamagedImages::Warn => {
                    warnings.push(format!("damaged image: {}", d.reason));
                    damage = Some(d.reason);
                }
            }
        }
    }
    let image = decode_pixels(&h, bytes)?;
    Ok(Decoded {
        image,
        warnings,
        damage,
    })
}

fn decode_pixels(h: &Header, bytes: &[u8]) -> Result<GreyImage, VisionError> {
    if h.format == Format::Png {
        if let Some(img) = decode_grey8_png(bytes) {
            return Ok(img);
        }
    }
    if h.format == Format::Pnm {
        if let Some(img) = raw_grey8_pgm(bytes) {
            return Ok(img);
        }
    }
    let img = decode_grey_unchecked(bytes)?;
    if img.width as u64 != h.width || img.height as u64 != h.height {
        return Err(VisionError::Undecodable);
    }
    Ok(img)
}
