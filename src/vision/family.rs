//! AprilTag families as one type: parsed once at the edge (cell file, CLI flag, HTTP field), then
//! carried typed to the detector, the tag renderer and the calibration boards.

use super::VisionError;
use apriltag_sys as sys;

/// The families the bundled AprilTag library ships.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum TagFamily {
    Tag16h5,
    Tag25h9,
    #[default]
    Tag36h11,
    TagCircle21h7,
    TagCircle49h12,
    TagCustom48h12,
    TagStandard41h12,
    TagStandard52h13,
}

type Create = unsafe extern "C" fn() -> *mut sys::apriltag_family_t;
type Destroy = unsafe extern "C" fn(*mut sys::apriltag_family_t);

impl TagFamily {
    /// Every family, in the order the library lists them.
    pub const ALL: [TagFamily; 8] = [
        TagFamily::Tag16h5,
        TagFamily::Tag25h9,
        TagFamily::Tag36h11,
        TagFamily::TagCircle21h7,
        TagFamily::TagCircle49h12,
        TagFamily::TagCustom48h12,
        TagFamily::TagStandard41h12,
        TagFamily::TagStandard52h13,
    ];

    /// The library's name of the family (`"tag36h11"`).
    pub const fn name(self) -> &'static str {
        match self {
            TagFamily::Tag16h5 => "tag16h5",
            TagFamily::Tag25h9 => "tag25h9",
            TagFamily::Tag36h11 => "tag36h11",
            TagFamily::TagCircle21h7 => "tagCircle21h7",
            TagFamily::TagCircle49h12 => "tagCircle49h12",
            TagFamily::TagCustom48h12 => "tagCustom48h12",
            TagFamily::TagStandard41h12 => "tagStandard41h12",
            TagFamily::TagStandard52h13 => "tagStandard52h13",
        }
    }

    /// The family named `s` (exactly, as the library spells it); `UnknownFamily` otherwise.
    pub fn parse(s: &str) -> Result<TagFamily, VisionError> {
        TagFamily::ALL
            .iter()
            .copied()
            .find(|f| f.name() == s)
            .ok_or_else(|| VisionError::UnknownFamily(s.to_string()))
    }

    /// The names of every family, for error messages and documentation.
    pub fn names() -> Vec<&'static str> {
        TagFamily::ALL.iter().map(|f| f.name()).collect()
    }

    /// Cells across the square the detector finds (the library's `width_at_border`: 8 for
    /// tag36h11), whose side is the tag size.
    pub fn cells_across(self) -> Result<u32, VisionError> {
        let (create, destroy) = self.c_functions();
        // SAFETY: the family is created, read and destroyed here.
        unsafe {
            let fam = create();
            if fam.is_null() {
                return Err(VisionError::Detector("family could not be created".into()));
            }
            let w = (*fam).width_at_border as u32;
            destroy(fam);
            Ok(w)
        }
    }

    /// The printed tag's side (its white border included) over the detected square's: the
    /// library's `total_width / width_at_border` (10 / 8 for tag36h11), without creating the family.
    pub const fn printed_scale(self) -> f64 {
        let (total, border) = match self {
            TagFamily::Tag16h5 => (8.0, 6.0),
            TagFamily::Tag25h9 => (9.0, 7.0),
            TagFamily::Tag36h11 => (10.0, 8.0),
            TagFamily::TagCircle21h7 => (9.0, 5.0),
            TagFamily::TagCircle49h12 => (11.0, 5.0),
            TagFamily::TagCustom48h12 => (10.0, 6.0),
            TagFamily::TagStandard41h12 => (9.0, 5.0),
            TagFamily::TagStandard52h13 => (10.0, 6.0),
        };
        total / border
    }

    pub(crate) fn detector_family(self) -> apriltag::Family {
        match self {
            TagFamily::Tag16h5 => apriltag::Family::tag_16h5(),
            TagFamily::Tag25h9 => apriltag::Family::tag_25h9(),
            TagFamily::Tag36h11 => apriltag::Family::tag_36h11(),
            TagFamily::TagCircle21h7 => apriltag::Family::tag_circle_21h7(),
            TagFamily::TagCircle49h12 => apriltag::Family::tag_circle_49h12(),
            TagFamily::TagCustom48h12 => apriltag::Family::tag_custom_48h12(),
            TagFamily::TagStandard41h12 => apriltag::Family::tag_standard_41h12(),
            TagFamily::TagStandard52h13 => apriltag::Family::tag_standard_52h13(),
        }
    }

    /// The C library's constructor and destructor of the family's code table.
    pub(crate) fn c_functions(self) -> (Create, Destroy) {
        match self {
            TagFamily::Tag16h5 => (sys::tag16h5_create, sys::tag16h5_destroy),
            TagFamily::Tag25h9 => (sys::tag25h9_create, sys::tag25h9_destroy),
            TagFamily::Tag36h11 => (sys::tag36h11_create, sys::tag36h11_destroy),
            TagFamily::TagCircle21h7 => (sys::tagCircle21h7_create, sys::tagCircle21h7_destroy),
            TagFamily::TagCircle49h12 => (sys::tagCircle49h12_create, sys::tagCircle49h12_destroy),
            TagFamily::TagCustom48h12 => (sys::tagCustom48h12_create, sys::tagCustom48h12_destroy),
            TagFamily::TagStandard41h12 => (sys::tagStandard41h12_create, sys::tagStandard41h12_destroy),
            TagFamily::TagStandard52h13 => (sys::tagStandard52h13_create, sys::tagStandard52h13_destroy),
        }
    }
}

impl std::fmt::Display for TagFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TagFamily {
    type Err = VisionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        TagFamily::parse(s)
    }
}
