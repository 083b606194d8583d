//! The fixed values of one image's plan, shared by its steps.

use super::plan::PickRequest;
use super::uncertainty::Chain;
use crate::config::{Cell, RobotCell};
use crate::geometry::frames::Transform;
use crate::geometry::frames::{Base, World};

/// The cell, the request and the camera and work plane at capture of one image.
pub(super) struct Context<'a> {
    pub cell: &'a Cell,
    pub rc: &'a RobotCell,
    pub req: &'a PickRequest,
    /// The camera and the work plane at capture (also the σ budget's frame chain).
    pub chain: Chain<'a>,
    pub base_from_world: Transform<Base, World>,
}
