//! Simulation: the ground-truth scene renderer and the textbook's grid operations. The service does
//! not need this floor; tests, benches and `workcell render` do.

pub mod book;
pub mod render;
pub mod scene_set;
