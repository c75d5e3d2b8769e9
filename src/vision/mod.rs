//! Vision: camera geometry and finding the target in frames.
//!
//! `geometry` and `detector` are pure cores; `task` is the shell that runs the
//! detector on every frame a camera delivers.

pub mod detector;
pub mod geometry;
pub mod task;
