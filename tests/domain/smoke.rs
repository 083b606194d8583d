//! Native libraries link and run: OpenCV decodes (JPEG and PNG) and the bundled AprilTag C library
//! detects tags in a real photo.

use std::path::PathBuf;
use workcell::vision::{decode_grey, encode_png, DetectorConfig, TagDetector, VisionError};

fn photo(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("images/reference/apriltag_photos")
        .join(name)
}

/// Expected detections: `id, (x y) (x y) (x y) (x y)` in the AprilTag pixel convention.
fn expected(name: &str) -> Vec<(usize, [[f64; 2]; 4])> {
    let text = std::fs::read_to_string(photo(name)).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (id, rest) = l.split_once(',').unwrap();
            let nums: Vec<f64> = rest
                .replace(['(', ')', ','], " ")
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect();
            let c = |i: usize| [nums[2 * i], nums[2 * i + 1]];
            (id.trim().parse().unwrap(), [c(0), c(1), c(2), c(3)])
        })
        .collect()
}

#[test]
fn opencv_decodes_jpeg_and_png_round_trip() {
    let bytes = std::fs::read(photo("33369213973_9d9bb4cc96_c.jpg")).unwrap();
    let img = decode_grey(&bytes).unwrap();
    assert_eq!((img.width, img.height), (799, 533));
    let png = encode_png(&img).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let back = decode_grey(&png).unwrap();
    assert_eq!(back, img, "PNG is lossless");
}

#[test]
fn corrupt_and_empty_images_are_errors() {
    assert_eq!(decode_grey(&[]), Err(VisionError::EmptyImage));
    assert_eq!(
        decode_grey(b"definitely not an image"),
        Err(VisionError::Unsupported)
    );
    let bytes = std::fs::read(photo("33369213973_9d9bb4cc96_c.jpg")).unwrap();
    let png = encode_png(&decode_grey(&bytes).unwrap()).unwrap();
    // A PNG cut to its header is refused, not a panic.
    assert!(decode_grey(&png[..40]).is_err());
}

#[test]
fn apriltag_detector_finds_the_published_tags() {
    // The library's own test settings: quad_decimate = 1, refine_edges off, 2 corrected bits (the
    // default of apriltag_detector_add_family).
    let cfg = DetectorConfig {
        refine_edges: false,
        max_hamming: 2,
        ..Default::default()
    };
    let mut det = TagDetector::new(&cfg).unwrap();
    for (jpg, txt) in [
        ("33369213973_9d9bb4cc96_c.jpg", "33369213973_9d9bb4cc96_c.txt"),
        ("34085369442_304b6bafd9_c.jpg", "34085369442_304b6bafd9_c.txt"),
        ("34139872896_defdb2f8d9_c.jpg", "34139872896_defdb2f8d9_c.txt"),
    ] {
        let img = decode_grey(&std::fs::read(photo(jpg)).unwrap()).unwrap();
        let found = det.detect(&img).unwrap();
        let want = expected(txt);
        assert_eq!(found.len(), want.len(), "{jpg}: tag count");
        // Every expected tag is matched by a detection whose corners agree within 0.2 px after
        // converting the library convention (k + 0.5) to ours (k).
        for (id, corners) in &want {
            let hit = found.iter().any(|d| {
                d.id == *id
                    && d.corners_px.iter().zip(corners).all(|(a, b)| {
                        ((a[0] + 0.5) - b[0]).abs() <= 0.2 && ((a[1] + 0.5) - b[1]).abs() <= 0.2
                    })
            });
            assert!(hit, "{jpg}: expected tag {id} at {corners:?} not found");
        }
    }
}

#[test]
fn unknown_family_is_refused_with_its_code() {
    let e = workcell::vision::TagFamily::parse("tag99h99").unwrap_err();
    assert!(matches!(e, VisionError::UnknownFamily(_)));
    assert_eq!(e.code(), workcell::error::ErrorCode::UnknownTagFamily);
    assert!(e.to_string().contains("tag36h11"), "{e}");
}

#[test]
fn tiny_and_odd_images_never_crash_the_detector() {
    // A 1×1 PNG used to crash the C library (found by schemathesis); every size from 1 to 40 a side,
    // both flat and noisy, now answers without a crash.
    for decimate in [1.0f32, 2.0] {
        let mut det = TagDetector::new(&DetectorConfig {
            decimate,
            ..Default::default()
        })
        .unwrap();
        for w in 1..=40usize {
            for h in [1usize, 2, 3, 7, 8, 9, 16, 33] {
                let img = workcell::vision::GreyImage {
                    width: w,
                    height: h,
                    data: (0..w * h).map(|i| (i * 37 % 251) as u8).collect(),
                };
                assert!(det.detect(&img).unwrap().is_empty());
            }
        }
    }
}

#[test]
fn detection_in_a_window_equals_detection_in_the_whole_image() {
    // The first reference photo: each tag found in a window around it has the same id and corners
    // within 0.1 px of the whole image's (the windows start on the library's 4×4 threshold tiles; what
    // remains is the library's clustering, whose hashing depends on the image size), and its shifted
    // homography maps to the same pixels.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("images/reference/apriltag_photos");
    let jpg = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .min()
        .unwrap();
    let img = decode_grey(&std::fs::read(jpg).unwrap()).unwrap();
    let mut det = TagDetector::new(&DetectorConfig::default()).unwrap();
    let whole = det.detect(&img).unwrap();
    assert!(!whole.is_empty());
    let mut worst = 0.0f64;
    for d in &whole {
        let xs = d.corners_px.iter().map(|c| c[0]);
        let ys = d.corners_px.iter().map(|c| c[1]);
        let (x0, x1) = (xs.clone().fold(f64::MAX, f64::min), xs.fold(f64::MIN, f64::max));
        let (y0, y1) = (ys.clone().fold(f64::MAX, f64::min), ys.fold(f64::MIN, f64::max));
        let m = 0.5 * (x1 - x0).max(y1 - y0);
        let wx0 = (x0 - m).max(0.0) as usize;
        let wy0 = (y0 - m).max(0.0) as usize;
        let wx1 = ((x1 + m) as usize).min(img.width);
        let wy1 = ((y1 + m) as usize).min(img.height);
        let found = det.detect_in(&img, (wx0, wy0, wx1 - wx0, wy1 - wy0)).unwrap();
        // (A photo may show the same id twice: take the one at this tag's centre.)
        let w = found
            .iter()
            .filter(|f| f.id == d.id)
            .min_by(|a, b| {
                let da = (a.center_px[0] - d.center_px[0]).hypot(a.center_px[1] - d.center_px[1]);
                let db = (b.center_px[0] - d.center_px[0]).hypot(b.center_px[1] - d.center_px[1]);
                da.total_cmp(&db)
            })
            .expect("tag found in its window");
        for (a, b) in w.corners_px.iter().zip(&d.corners_px) {
            let e = (a[0] - b[0]).hypot(a[1] - b[1]);
            worst = worst.max(e);
            assert!(e < 0.1, "corner {a:?} vs {b:?}");
        }
        // The shifted homography maps the tag's (−1, 1) corner where the whole-image one does.
        let map = |h: &[[f64; 3]; 3]| {
            let (x, y) = (-1.0, 1.0);
            let z = h[2][0] * x + h[2][1] * y + h[2][2];
            [
                (h[0][0] * x + h[0][1] * y + h[0][2]) / z,
                (h[1][0] * x + h[1][1] * y + h[1][2]) / z,
            ]
        };
        let (p, q) = (map(&w.homography), map(&d.homography));
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 0.1);
    }
    println!("window vs whole image: worst corner difference {worst:.4} px");
    assert!(det.detect_in(&img, (0, 0, img.width + 1, 10)).is_err());
}
