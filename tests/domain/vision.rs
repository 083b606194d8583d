//! Image analysis: the book's Chapter 11 worked examples, analytic moment values, Otsu against
//! OpenCV, and every bad-input error code.
#![allow(clippy::needless_range_loop)] // index loops read like the book's (row, col) tables

use workcell::sim::book::{self, masks, Border, Connectivity, Grid};
use workcell::vision::blobs::{find_blobs, Moments};
use workcell::vision::threshold::{self, Method};
use workcell::vision::{decode_grey, encode_png, GreyImage, VisionError};

fn grid(rows: &[&[f64]]) -> Grid {
    rows.iter().map(|r| r.to_vec()).collect()
}

#[test]
fn ex11_5_convolution() {
    let img = grid(&[
        &[5.0, 6.0, 2.0, 8.0],
        &[3.0, 3.0, 5.0, 6.0],
        &[4.0, 3.0, 2.0, 6.0],
        &[8.0, 6.0, 5.0, 9.0],
    ]);
    let mask = grid(&[&[0.0, 0.0, 1.0], &[1.0, 1.0, 1.0], &[1.0, 0.0, 0.0]]);
    let out = book::convolve(&img, &mask, Border::Zero, false);
    let want = [
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 3.4, 5.0, 0.0],
        [0.0, 4.4, 4.6, 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ];
    for r in 0..4 {
        for c in 0..4 {
            assert!(
                (out[r][c] - want[r][c]).abs() < 1e-12,
                "({r},{c}) = {}",
                out[r][c]
            );
        }
    }
    let rounded = book::convolve(&img, &mask, Border::Zero, true);
    assert_eq!(
        [rounded[1][1], rounded[1][2], rounded[2][1], rounded[2][2]],
        [3.0, 5.0, 4.0, 5.0]
    );
}

#[test]
fn ex11_6_impulse_response_is_the_mask_rotated() {
    let mask: Grid = (0..7)
        .map(|r| (0..7).map(|c| (r * 7 + c) as f64 - 20.0).collect())
        .collect();
    // Force S = 1 by making the sum zero-free: scale compensation — use a mask whose sum is 1.
    let s: f64 = mask.iter().flatten().sum();
    let mut m = mask.clone();
    m[3][3] += 1.0 - s; // now Σ = 1
    let mut img = vec![vec![0.0; 15]; 15];
    img[7][7] = 1.0;
    let out = book::convolve(&img, &m, Border::Zero, false);
    for i in 0..7 {
        for j in 0..7 {
            assert_eq!(out[7 - 3 + i][7 - 3 + j], m[6 - i][6 - j]);
        }
    }
    // The first and last 3 rows and columns are not computed (zero border).
    assert!(out[..3]
        .iter()
        .chain(&out[12..])
        .all(|r| r.iter().all(|&v| v == 0.0)));
}

#[test]
fn fig11_29_averaging_and_median_on_a_spike() {
    let mut img = vec![vec![20.0; 5]; 5];
    img[2][2] = 100.0;
    let avg = book::convolve(&img, &masks::mean3(), Border::Keep, true);
    for r in 1..4 {
        for c in 1..4 {
            assert_eq!(avg[r][c], 29.0);
        }
    }
    let med = book::median(&img, 3);
    assert_eq!(med[2][2], 20.0);
    assert!(med.iter().flatten().all(|&v| v == 20.0), "no new grey levels");
}

#[test]
fn fig11_33_median_lists() {
    assert_eq!(
        book::median_of(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]),
        5.0
    );
    assert_eq!(
        book::median_of(&[1.0, 2.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.0]),
        4.0
    );
}

#[test]
fn fig11_37_laplacian_1_on_a_spike() {
    let mut img = vec![vec![20.0; 5]; 4];
    img[1][1] = 100.0;
    let out = book::convolve(&img, &masks::laplacian_1(), Border::Zero, false);
    assert_eq!(out[1][1], 320.0);
    assert_eq!(out[1][3], 0.0, "block centred at column 4");
    assert_eq!(out[2][2], -80.0, "diagonal neighbour (DERIVED)");
}

#[test]
fn ex11_8_hough_mc() {
    let pts = [(-1.5, 4.0), (-0.6, 3.4), (1.5, 2.0), (2.0, 3.0), (3.0, 1.0)];
    let ((m, c), inliers) = book::hough_mc(&pts, 1e-3).unwrap();
    assert!(
        (m + 2.0 / 3.0).abs() < 1e-9 && (c - 3.0).abs() < 1e-9,
        "m = {m}, c = {c}"
    );
    assert_eq!(inliers, vec![0, 1, 2, 4], "outlier (2,3)");
}

#[test]
fn hough_lines_rho_theta_finds_a_line() {
    // Points on the line x + y = 20 (θ = 45°, r = 20/√2).
    let mut bin = vec![vec![false; 30]; 30];
    for x in 0..=20 {
        bin[20 - x][x] = true;
    }
    let top = book::hough_lines(&bin, 180, 1);
    let (votes, r, theta) = top[0];
    assert!(votes >= 20);
    assert!(
        (theta.to_degrees() - 45.0).abs() < 1.01 && (r - 20.0 / 2f64.sqrt()).abs() < 1.0,
        "{r} {theta}"
    );
}

/// EX11.12's reconstructed grid, x = 1..6 from the left, y = 1..4 from the bottom.
fn ex11_12_pixels() -> Vec<(f64, f64)> {
    vec![
        (4, 4),
        (1, 3),
        (2, 3),
        (3, 3),
        (4, 3),
        (6, 3),
        (1, 2),
        (3, 2),
        (4, 2),
        (5, 2),
        (6, 2),
        (3, 1),
    ]
    .into_iter()
    .map(|(x, y)| (x as f64, y as f64))
    .collect()
}

#[test]
fn ex11_12_moments() {
    let m = Moments::from_pixels(ex11_12_pixels());
    assert_eq!(
        (m.m00, m.m10, m.m01, m.m20, m.m02),
        (12.0, 42.0, 30.0, 178.0, 82.0)
    );
    assert_eq!(m.centroid(), (3.5, 2.5));
    assert!((m.mu20 - 31.0).abs() < 1e-12 && (m.mu02 - 7.0).abs() < 1e-12);
    assert!((m.hu()[0] - 456.0 / 1728.0).abs() < 1e-12, "MI1 = {}", m.hu()[0]);
}

#[test]
fn der_lr_left_right_boundary() {
    let rows = [
        ".........",
        ".........",
        "..XXXX...",
        "..XXXXX..",
        "...XXXX..",
        ".........",
    ];
    let bin: Vec<Vec<bool>> = rows
        .iter()
        .map(|r| r.chars().map(|c| c == 'X').collect())
        .collect();
    let path = book::left_right_trace(&bin);
    let name = |(r, c): (usize, usize)| format!("{}{}", r + 1, (b'a' + c as u8) as char);
    let got: Vec<String> = path.into_iter().map(name).collect();
    assert_eq!(got, ["3c", "3d", "3e", "3f", "4g", "5g", "5f", "5e", "5d", "4c"]);
    assert_eq!(bin.iter().flatten().filter(|v| **v).count(), 13);
}

#[test]
fn connectivity_sets_and_morphology() {
    // A diagonal pair: one region under ×4 and 8, two under +4.
    let bin = vec![vec![true, false], vec![false, true]];
    assert_eq!(book::label(&bin, Connectivity::Plus4).1, 2);
    assert_eq!(book::label(&bin, Connectivity::Cross4).1, 1);
    assert_eq!(book::label(&bin, Connectivity::Eight).1, 1);
    // Horizontal neighbours: not connected under H6 (rows above/below only), connected under V6.
    let pair = vec![vec![true, true]];
    assert_eq!(book::label(&pair, Connectivity::H6).1, 2);
    assert_eq!(book::label(&pair, Connectivity::V6).1, 1);
    // Erode a 5×5 square → 3×3; dilate back → 5×5; a ring's hole is filled.
    let mut sq = vec![vec![false; 9]; 9];
    for r in 2..7 {
        for c in 2..7 {
            sq[r][c] = true;
        }
    }
    let e = book::erode(&sq);
    assert_eq!(e.iter().flatten().filter(|v| **v).count(), 9);
    assert_eq!(book::dilate(&e), sq);
    assert_eq!(book::open(&sq), sq);
    let mut ring = sq.clone();
    ring[4][4] = false;
    assert_eq!(book::fill_holes(&ring), sq);
    assert_eq!(book::close(&ring), sq);
    let sk = book::skeleton(&sq);
    assert!(sk.iter().flatten().filter(|v| **v).count() <= 5 && sk[4][4]);
}

#[test]
fn edge_operators() {
    let img: Grid = (0..6)
        .map(|_| (0..6).map(|c| if c < 3 { 10.0 } else { 50.0 }).collect())
        .collect();
    let sob = book::gradient_magnitude(&img, &masks::sobel_x(), &masks::sobel_y());
    assert_eq!(sob[2][2], 160.0); // (−1·10 −2·10 −1·10 + 1·50 + 2·50 + 1·50)
    let pre = book::gradient_magnitude(&img, &masks::prewitt_x(), &masks::prewitt_y());
    assert_eq!(pre[2][3], 120.0);
    let rob = book::roberts(&img);
    assert!((rob[2][2] - 40.0 * 2f64.sqrt()).abs() < 1e-12);
    let lap = book::convolve(&img, &masks::laplacian_0_90(), Border::Zero, false);
    assert_eq!(lap[2][2], 40.0);
    assert_eq!(
        book::threshold(&grid(&[&[4.0, 4.5, 5.0]]), 4.5),
        vec![vec![false, true, true]]
    );
}

fn draw(width: usize, height: usize, inside: impl Fn(f64, f64) -> bool) -> GreyImage {
    let mut img = GreyImage::new(width, height, 0);
    for y in 0..height {
        for x in 0..width {
            if inside(x as f64, y as f64) {
                img.set(x, y, 255);
            }
        }
    }
    img
}

#[test]
fn analytic_hu_values_and_orientation() {
    let sq = draw(300, 300, |x, y| {
        (100.0..200.0).contains(&x) && (100.0..200.0).contains(&y)
    });
    let b = &find_blobs(&sq, true, 10).unwrap()[0];
    assert_eq!(b.area_px, 10_000.0);
    assert!((b.hu[0] - 0.16665).abs() < 1e-5, "square Hu1 {}", b.hu[0]);
    assert!(b.orientation_ambiguous);
    assert_eq!(b.holes, 0);
    assert!((b.min_aspect_ratio - 1.0).abs() < 1e-9);
    let rect = draw(400, 300, |x, y| {
        (100.0..300.0).contains(&x) && (100.0..150.0).contains(&y)
    });
    let b = &find_blobs(&rect, true, 10).unwrap()[0];
    assert!(
        (b.hu[0] - 0.35415).abs() < 1e-5 && (b.hu[1] - 0.0976563).abs() < 1e-6,
        "{:?}",
        b.hu
    );
    assert!((b.min_rect_length_px - 200.0).abs() < 1e-6 && (b.min_rect_width_px - 50.0).abs() < 1e-6);
    assert!((b.min_aspect_ratio - 0.25).abs() < 1e-6);
    let disk = draw(300, 300, |x, y| {
        (x - 150.0).powi(2) + (y - 150.0).powi(2) <= 80.0 * 80.0
    });
    let b = &find_blobs(&disk, true, 10).unwrap()[0];
    assert!(
        (b.hu[0] - 1.0 / (2.0 * std::f64::consts::PI)).abs() < 1e-4,
        "disk Hu1 {}",
        b.hu[0]
    );
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let ell = draw(400, 400, |x, y| {
        let (dx, dy) = (x - 200.0, y - 200.0);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        (u / 120.0).powi(2) + (v / 40.0).powi(2) <= 1.0
    });
    let b = &find_blobs(&ell, true, 10).unwrap()[0];
    let deg = b.orientation_rad.to_degrees();
    assert!(
        (deg - 30.0).abs() < 0.1 || (deg + 150.0).abs() < 0.1,
        "ellipse at {deg}°"
    );
    // A ring has one hole.
    let ring = draw(200, 200, |x, y| {
        let r2 = (x - 100.0).powi(2) + (y - 100.0).powi(2);
        (900.0..=3600.0).contains(&r2)
    });
    assert_eq!(find_blobs(&ring, true, 10).unwrap()[0].holes, 1);
}

#[test]
fn orientation_of_an_asymmetric_part_is_unambiguous() {
    // An L-shape: its 180° choice follows the heavier arm, and rotating the part by 180° flips it.
    let l1 = draw(300, 300, |x, y| {
        ((100.0..220.0).contains(&x) && (100.0..130.0).contains(&y))
            || ((100.0..130.0).contains(&x) && (100.0..160.0).contains(&y))
    });
    let l2 = draw(300, 300, |x, y| l1.get(299 - x as usize, 299 - y as usize) == 255);
    let a = &find_blobs(&l1, true, 10).unwrap()[0];
    let b = &find_blobs(&l2, true, 10).unwrap()[0];
    assert!(!a.orientation_ambiguous && !b.orientation_ambiguous);
    let d = workcell::geometry::frames::wrap_pi(a.orientation_rad - b.orientation_rad).abs();
    assert!(
        (d - std::f64::consts::PI).abs() < 1e-9,
        "{} vs {}",
        a.orientation_rad,
        b.orientation_rad
    );
}

#[test]
fn otsu_equals_opencv_and_thresholds_apply() {
    let mut img = GreyImage::new(64, 64, 0);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = if i % 64 < 20 {
            40 + (i % 7) as u8 * 3
        } else {
            180 + (i % 11) as u8 * 4
        };
    }
    let t = threshold::otsu(&threshold::histogram(&img));
    assert_eq!(t, threshold::otsu_opencv(&img).unwrap());
    let (mask, used) = threshold::apply(&img, Method::Otsu, false).unwrap();
    assert_eq!(used, Some(t + 1));
    assert_eq!(mask.data.iter().filter(|&&v| v == 255).count(), 64 * 44);
    let v = threshold::valley(&threshold::histogram(&img)).unwrap();
    assert!(v > 60 && v < 180, "valley {v}");
    let (inv, _) = threshold::apply(&img, Method::Fixed(100), true).unwrap();
    assert_eq!(inv.data.iter().filter(|&&v| v == 255).count(), 64 * 20);
    let (ad, _) = threshold::apply(&img, Method::AdaptiveMean { block: 11, c: 2.0 }, false).unwrap();
    assert_eq!(ad.data.len(), 64 * 64);
    assert!(threshold::apply(&img, Method::AdaptiveGaussian { block: 4, c: 0.0 }, false).is_err());
}

#[test]
fn every_bad_image_has_its_code() {
    let img = draw(64, 48, |x, _| x > 20.0);
    let png = encode_png(&img).unwrap();
    assert_eq!(decode_grey(&png).unwrap(), img);
    let code = |b: &[u8]| decode_grey(b).unwrap_err().code();
    assert_eq!(code(&[]), "EMPTY_IMAGE");
    assert_eq!(code(b"GIF89a..."), "UNSUPPORTED_IMAGE");
    assert_eq!(code(&png[..png.len() - 20]), "TRUNCATED_IMAGE");
    // Header claims 100000 × 100000 (10 GP): refused before any allocation.
    let mut bomb = png.clone();
    bomb[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    bomb[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    assert!(matches!(decode_grey(&bomb), Err(VisionError::TooLarge { .. })));
    let mut zero = png.clone();
    zero[16..20].copy_from_slice(&0u32.to_be_bytes());
    assert_eq!(code(&zero), "ZERO_SIZE_IMAGE");
    let mut corrupt = png.clone();
    for b in corrupt[40..png.len() - 20].iter_mut() {
        *b ^= 0x5A;
    }
    assert_eq!(code(&corrupt), "CORRUPT_IMAGE");
    // PGM, BMP headers are read too.
    let pgm = [b"P5\n64 48\n255\n".as_slice(), &img.data].concat();
    assert_eq!(decode_grey(&pgm).unwrap(), img);
    assert_eq!(code(&pgm[..100]), "TRUNCATED_IMAGE");
    let mut huge_pgm = b"P5\n90000 90000\n255\n".to_vec();
    huge_pgm.extend_from_slice(&[0u8; 16]);
    assert_eq!(code(&huge_pgm), "IMAGE_TOO_LARGE");
}

#[test]
fn grey_png_fast_path_is_lossless_and_checks_crc() {
    // A noisy 1280×720 image (the size the cell's camera delivers): the zune-png path must give back
    // exactly the pixels that were encoded.
    let mut rng = workcell::sim::render::Rng::new(11);
    let img = GreyImage {
        width: 1280,
        height: 720,
        data: (0..1280 * 720)
            .map(|i| ((i % 1280) as f64 * 0.15 + rng.normal() * 20.0 + 60.0).clamp(0.0, 255.0) as u8)
            .collect(),
    };
    let png = encode_png(&img).unwrap();
    assert_eq!(decode_grey(&png).unwrap(), img);
    // One flipped bit in the middle of the compressed data: the CRC check refuses it.
    let mut bad = png.clone();
    let mid = png.len() / 2;
    bad[mid] ^= 0x01;
    assert_eq!(decode_grey(&bad).unwrap_err().code(), "CORRUPT_IMAGE");
}

#[test]
fn labelling_the_foreground_box_equals_labelling_the_whole_mask() {
    use workcell::vision::blobs::find_blobs;
    // Off-centre shapes: a disk, a ring (one hole) and a bar, on a 400×300 mask.
    let img = draw(400, 300, |x, y| {
        let disk = (x - 250.0).hypot(y - 80.0) < 20.0;
        let r = (x - 300.0).hypot(y - 200.0);
        let ring = (10.0..25.0).contains(&r);
        let bar = (180.0..260.0).contains(&x) && (150.0..170.0).contains(&y);
        disk || ring || bar
    });
    let (mask, _) =
        workcell::vision::threshold::apply(&img, workcell::vision::threshold::Method::Fixed(128), false)
            .unwrap();
    let roi = find_blobs(&mask, true, 50).unwrap();
    // The same mask with a pixel in two opposite corners: the box is then the whole image.
    let mut whole = mask.clone();
    whole.data[0] = 255;
    let n = whole.data.len();
    whole.data[n - 1] = 255;
    let full = find_blobs(&whole, true, 50).unwrap();
    assert_eq!(roi.len(), 3);
    assert_eq!(full.len(), 3);
    for (a, b) in roi.iter().zip(&full) {
        let mut va = serde_json::to_value(workcell::api::Blob::from(a)).unwrap();
        let mut vb = serde_json::to_value(workcell::api::Blob::from(b)).unwrap();
        // Label numbers count the corner pixels too; everything else must be identical.
        va["label"] = serde_json::Value::Null;
        vb["label"] = serde_json::Value::Null;
        assert_eq!(va, vb);
    }
    // An empty mask has no blobs.
    let empty = GreyImage::new(64, 48, 0);
    assert!(find_blobs(&empty, true, 1).unwrap().is_empty());
}

/// JPEG variants OpenCV (libjpeg) writes: grey and colour (4:2:0), restart intervals, optimised
/// Huffman tables, progressive.
fn jpeg_variants(img: &GreyImage) -> Vec<(&'static str, Vec<u8>)> {
    use opencv::core::{Mat, Vector};
    use opencv::imgcodecs::*;
    use opencv::prelude::*;
    let grey = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.data)
        .unwrap()
        .try_clone()
        .unwrap();
    let mut colour = Mat::default();
    opencv::imgproc::cvt_color(&grey, &mut colour, opencv::imgproc::COLOR_GRAY2BGR, 0).unwrap();
    // Give the chroma channels content too.
    let mut chans = Vector::<Mat>::new();
    opencv::core::split(&colour, &mut chans).unwrap();
    let mut flipped = Mat::default();
    opencv::core::flip(&chans.get(0).unwrap(), &mut flipped, 1).unwrap();
    chans.set(0, flipped).unwrap();
    opencv::core::merge(&chans, &mut colour).unwrap();
    let enc = |m: &Mat, p: &[i32]| {
        let mut out = Vector::<u8>::new();
        imencode(".jpg", m, &mut out, &Vector::from_slice(p)).unwrap();
        out.to_vec()
    };
    vec![
        ("grey", enc(&grey, &[IMWRITE_JPEG_QUALITY, 90])),
        (
            "grey restart 3",
            enc(&grey, &[IMWRITE_JPEG_QUALITY, 50, IMWRITE_JPEG_RST_INTERVAL, 3]),
        ),
        ("grey optimised", enc(&grey, &[IMWRITE_JPEG_OPTIMIZE, 1])),
        ("colour 4:2:0", enc(&colour, &[IMWRITE_JPEG_QUALITY, 95])),
        ("colour restart 1", enc(&colour, &[IMWRITE_JPEG_RST_INTERVAL, 1])),
        ("grey progressive", enc(&grey, &[IMWRITE_JPEG_PROGRESSIVE, 1])),
        ("colour progressive", enc(&colour, &[IMWRITE_JPEG_PROGRESSIVE, 1])),
    ]
}

#[test]
fn damaged_jpeg_and_png_data_is_found_and_trailing_bytes_are_allowed() {
    use workcell::vision::image::{decode_inspected, DamagedImages};
    use workcell::vision::integrity;
    let mut rng = workcell::sim::render::Rng::new(5);
    // 203 × 157: partial MCUs on both axes.
    let img = GreyImage {
        width: 203,
        height: 157,
        data: (0..203 * 157)
            .map(|i| ((i % 203) as f64 * 0.8 + rng.normal() * 25.0 + 60.0).clamp(0.0, 255.0) as u8)
            .collect(),
    };
    let code = |b: &[u8]| decode_grey(b).unwrap_err().code().as_str();
    for (name, jpg) in jpeg_variants(&img) {
        let whole = integrity::jpeg(&jpg);
        assert_eq!(
            whole,
            integrity::Integrity {
                trailing_bytes: 0,
                damage: None
            },
            "{name}"
        );
        assert_eq!(decode_grey(&jpg).unwrap().width, 203, "{name}");
        // Bytes after EOI: decoded, with a note.
        let trailing = [jpg.as_slice(), &[0x5Au8; 100]].concat();
        let d = decode_inspected(&trailing, 1 << 30, DamagedImages::Reject).unwrap();
        assert_eq!(
            d.warnings,
            ["100 bytes after the end of the image data ignored"],
            "{name}"
        );
        if name.contains("progressive") {
            continue; // progressive scans get the marker-chain check only
        }
        // Cut to 70 % and an end marker appended: libjpeg would fill the rest with grey.
        let cut = [&jpg[..jpg.len() * 7 / 10], &[0xFF, 0xD9]].concat();
        assert_eq!(code(&cut), "TRUNCATED_IMAGE", "{name}");
        let d = decode_inspected(&cut, 1 << 30, DamagedImages::Warn).unwrap();
        assert!(
            d.damage.as_deref().unwrap().contains("ends before"),
            "{name}: {d:?}"
        );
        // A frame header that lies about the height, either way.
        let sof = jpg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        for (h, want) in [(300u16, "TRUNCATED_IMAGE"), (60, "CORRUPT_IMAGE")] {
            let mut lie = jpg.clone();
            lie[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
            assert_eq!(code(&lie), want, "{name}: height {h}");
        }
    }
    // PNG: bytes after IEND are a note (they were TRUNCATED_IMAGE), a chunk chain cut short and an
    // IEND appended is truncated.
    let png = encode_png(&img).unwrap();
    let trailing = [png.as_slice(), &[0u8; 200]].concat();
    let d = decode_inspected(&trailing, 1 << 30, DamagedImages::Reject).unwrap();
    assert_eq!((d.image, d.warnings.len()), (img.clone(), 1));
    let iend = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];
    let cut = [&png[..png.len() * 7 / 10], &iend[..]].concat();
    assert_eq!(code(&cut), "TRUNCATED_IMAGE");
    assert_eq!(integrity::png(&png).damage, None);
}

// Tests of the library's internal helpers (moved from its `#[cfg(test)]` modules, so the library is
// built once for the suite, not a second time as its own unit-test binary).

mod image_units_0 {
    use workcell::testing::raw_grey8_pgm;
    use workcell::vision::image::decode_checked;

    #[test]
    fn a_raw_pgm_frame_is_copied_as_opencv_reads_it() {
        let (w, h) = (37usize, 11usize);
        let data: Vec<u8> = (0..w * h).map(|i| (i * 7 % 256) as u8).collect();
        let mut b = format!("P5\n# a comment\n{w} {h}\n255\n").into_bytes();
        b.extend_from_slice(&data);
        let raw = raw_grey8_pgm(&b).expect("a mono8 PGM");
        let cv = workcell::testing::decode_grey_unchecked(&b).unwrap();
        assert_eq!((raw.width, raw.height), (w, h));
        assert_eq!(raw.data, cv.data);
        assert_eq!(decode_checked(&b, 1 << 20).unwrap().data, data);
        // Short data, 16-bit maxval, ASCII PGM: not the raw path.
        assert!(raw_grey8_pgm(&b[..b.len() - 1]).is_none());
        let mut deep = format!("P5\n{w} {h}\n65535\n").into_bytes();
        deep.extend(std::iter::repeat_n(0u8, 2 * w * h));
        assert!(raw_grey8_pgm(&deep).is_none());
        assert!(raw_grey8_pgm(b"P2\n2 1\n255\n0 255\n").is_none());
    }
}

mod image_units_1 {
    use workcell::testing::decode_grey8_png;

    /// The fast grey path decodes exactly what OpenCV's libpng decodes, whatever the row filters
    /// (each of PNG's five, and the encoder's adaptive choice), and refuses a flipped CRC.
    #[test]
    fn the_fast_grey_png_path_equals_opencv_for_every_filter() {
        let (w, h) = (331usize, 97usize);
        let mut seed = 12345u64;
        let data: Vec<u8> = (0..w * h)
            .map(|i| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // Smooth ramps plus noise: every filter has something to predict.
                ((i % w) as u64 / 2 + (i / w) as u64 + (seed >> 60)) as u8
            })
            .collect();
        let filters = [
            (png::FilterType::NoFilter, false),
            (png::FilterType::Sub, false),
            (png::FilterType::Up, false),
            (png::FilterType::Avg, false),
            (png::FilterType::Paeth, false),
            (png::FilterType::Sub, true),
        ];
        for (filter, adaptive) in filters {
            let mut bytes = Vec::new();
            {
                let mut enc = png::Encoder::new(&mut bytes, w as u32, h as u32);
                enc.set_color(png::ColorType::Grayscale);
                enc.set_depth(png::BitDepth::Eight);
                enc.set_filter(filter);
                enc.set_adaptive_filter(if adaptive {
                    png::AdaptiveFilterType::Adaptive
                } else {
                    png::AdaptiveFilterType::NonAdaptive
                });
                enc.write_header().unwrap().write_image_data(&data).unwrap();
            }
            let fast = decode_grey8_png(&bytes).expect("fast path takes grey PNG");
            let cv = workcell::testing::decode_grey_unchecked(&bytes).unwrap();
            assert_eq!((fast.width, fast.height), (w, h));
            assert_eq!(fast.data, cv.data, "{filter:?} adaptive {adaptive}");
            assert_eq!(fast.data, data);
            // A flipped bit in the image data breaks its CRC: the fast path refuses it.
            let mut bad = bytes.clone();
            let at = bad.len() - 20;
            bad[at] ^= 0x10;
            assert!(decode_grey8_png(&bad).is_none(), "{filter:?}");
        }
    }
}

/// A mask of random discs and rectangles (some overlapping, some touching the border) and noise.
fn random_mask(seed: u64, w: usize, h: usize) -> GreyImage {
    let mut s = seed | 1;
    let mut next = move |n: usize| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s % n.max(1) as u64) as usize
    };
    let mut img = GreyImage::new(w, h, 0);
    for _ in 0..1 + next(6) {
        let (cx, cy, r) = (next(w), next(h), 2 + next(w / 3));
        let disc = next(2) == 0;
        for y in cy.saturating_sub(r)..(cy + r).min(h) {
            for x in cx.saturating_sub(r)..(cx + r).min(w) {
                let (dx, dy) = (x as f64 - cx as f64, y as f64 - cy as f64);
                if !disc || dx * dx + dy * dy <= (r * r) as f64 {
                    img.set(x, y, 255);
                }
            }
        }
    }
    for _ in 0..next(w * h / 20) {
        let (x, y) = (next(w), next(h));
        img.set(x, y, if next(2) == 0 { 0 } else { 255 });
    }
    img
}

#[test]
fn the_random_masks_make_splits() {
    let mut n = 0;
    for seed in 1..200u64 {
        let mask = random_mask(seed * 7919, 80, 64);
        for blob in find_blobs(&mask, false, 1).unwrap() {
            if let Some(split) = workcell::vision::blobs::Splitter::new(&blob, false).unwrap() {
                n += usize::from(split.pieces(2).unwrap().is_some());
            }
        }
    }
    assert!(
        n >= 10,
        "only {n} of the random blobs split in two: the property test would test little"
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Any mask: every blob's splitter gives, for every k, nothing or k pieces that lie inside the
    /// blob (issue 33: a window whose first-ranked maximum was not its highest overran the bucket
    /// array). No panic, whatever the mask.
    #[test]
    fn the_splitter_takes_any_mask_and_its_pieces_lie_inside_the_blob(seed in 1u64.., w in 8usize..96, h in 8usize..96, eight in proptest::bool::ANY) {
        let mask = random_mask(seed, w, h);
        for blob in find_blobs(&mask, eight, 1).unwrap() {
            let Some(split) = workcell::vision::blobs::Splitter::new(&blob, eight).unwrap() else { continue };
            for k in 2..6 {
                let Some(pieces) = split.pieces(k).unwrap() else { continue };
                proptest::prop_assert_eq!(pieces.len(), k);
                let total: f64 = pieces.iter().map(|p| p.area_px).sum();
                proptest::prop_assert!(total <= blob.area_px + 1e-9, "{} > {}", total, blob.area_px);
                for p in &pieces {
                    proptest::prop_assert!(p.area_px > 0.0);
                    let [bx, by, bw, bh] = blob.bbox_px;
                    let c = p.centroid_px;
                    proptest::prop_assert!(c[0] >= bx as f64 - 0.5 && c[0] <= (bx + bw) as f64 + 0.5);
                    proptest::prop_assert!(c[1] >= by as f64 - 0.5 && c[1] <= (by + bh) as f64 + 0.5);
                }
            }
        }
    }
}
