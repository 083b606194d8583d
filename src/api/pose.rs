//! Poses on the wire: a transform as matrix, position, book RPY and quaternion, and in a robot
//! vendor's pendant format.

use crate::geometry::frames::{rpy_sets, Frame, Transform, VendorFormat};
use serde::Serialize;

/// A pose in every notation the answers use.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pose {
    /// 4×4 row-major, metres.
    pub matrix: [[f64; 4]; 4],
    pub position_m: [f64; 3],
    /// Book RPY (φa, φo, φn) in degrees, first solution set.
    pub rpy_deg: [f64; 3],
    pub quat_xyzw: [f64; 4],
}

impl Pose {
    pub fn of<D: Frame, S: Frame>(t: &Transform<D, S>) -> Self {
        let p = t.translation();
        let rpy = rpy_sets(t.rotation()).sets_rad[0];
        Pose {
            matrix: t.to_rows(),
            position_m: [p.x, p.y, p.z],
            rpy_deg: [rpy[0].to_degrees(), rpy[1].to_degrees(), rpy[2].to_degrees()],
            quat_xyzw: t.quat_xyzw(),
        }
    }
}

/// The wire name of a vendor format.
pub fn vendor_format_name(f: VendorFormat) -> &'static str {
    match f {
        VendorFormat::Abb => "abb",
        VendorFormat::Kuka => "kuka",
        VendorFormat::Fanuc => "fanuc",
        VendorFormat::Ur => "ur",
    }
}

/// A pose in a vendor's pendant format (see `VendorFormat` for each format's numbers and units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VendorPose {
    pub format: &'static str,
    pub position: [f64; 3],
    pub orientation: Vec<f64>,
}

impl VendorPose {
    pub fn of<D: Frame, S: Frame>(t: &Transform<D, S>, format: VendorFormat) -> Self {
        let v = crate::geometry::frames::VendorPose::from_transform(t, format);
        VendorPose {
            format: vendor_format_name(v.format),
            position: v.position,
            orientation: v.orientation,
        }
    }
}

/// A frame of a pick answer: matrix, position, quaternion and the vendor's format.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FramePose {
    pub matrix: [[f64; 4]; 4],
    pub position_m: [f64; 3],
    pub quat_xyzw: [f64; 4],
    pub vendor: VendorPose,
}

impl FramePose {
    pub fn of<D: Frame, S: Frame>(t: &Transform<D, S>, format: VendorFormat) -> Self {
        let p = t.translation();
        FramePose {
            matrix: t.to_rows(),
            position_m: [p.x, p.y, p.z],
            quat_xyzw: t.quat_xyzw(),
            vendor: VendorPose::of(t, format),
        }
    }
}
