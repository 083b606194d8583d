//! What a candidate target is (`part` or `tag`) and how its pose was measured, as types; their wire
//! text is [`Kind::as_str`] / [`Method::as_str`] (and their `Serialize`).

use super::uncertainty::Measured;

/// What a candidate is: a recognised part or a tagged object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Part,
    Tag,
}

impl Kind {
    /// The wire text: `part` or `tag`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Kind::Part => "part",
            Kind::Tag => "tag",
        }
    }
}

/// How a candidate's pose was measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The part's silhouette on the work plane (its moments).
    PartMoments,
    /// The tag names the object and its direction, its recognised silhouette gives the pose.
    TagAndSilhouette,
    /// The tag's corners back-projected onto the plane at the object's top face.
    TagOnPlane,
    /// The tag's own 6-DOF pose (IPPE).
    TagIppe,
}

impl Method {
    /// The wire text: `part_moments`, `tag_and_silhouette`, `tag_on_plane` or `tag_ippe`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::PartMoments => "part_moments",
            Method::TagAndSilhouette => "tag_and_silhouette",
            Method::TagOnPlane => "tag_on_plane",
            Method::TagIppe => "tag_ippe",
        }
    }

    /// What a candidate measured this way is: parts by their moments, tagged objects otherwise.
    pub fn kind(&self) -> Kind {
        match self {
            Method::PartMoments => Kind::Part,
            Method::TagAndSilhouette | Method::TagOnPlane | Method::TagIppe => Kind::Tag,
        }
    }

    /// How the σ budget's calibration terms treat the pose: rigid for a tag's own pose, on the plane
    /// otherwise.
    pub fn measured(&self) -> Measured {
        match self {
            Method::TagIppe => Measured::Rigid,
            Method::PartMoments | Method::TagAndSilhouette | Method::TagOnPlane => Measured::OnPlane,
        }
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl serde::Serialize for Kind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl serde::Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}
