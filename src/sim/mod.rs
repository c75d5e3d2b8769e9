//! The simulated head: PTU-D46 units, cameras, background and target.
//!
//! The cores (`ptu_axis`, `ptu_unit`, `target`, `world`, `camera`) are pure and
//! deterministic: state changes only through calls that carry a time. The
//! shells (`link`, `camera_task`) are the tasks that stand in, on the simulated
//! head, for the PTU drivers and the camera backends; `ptu_emulated` runs the
//! real driver session against the byte-level emulator in virtual time.

pub mod camera;
pub mod camera_task;
pub mod link;
pub mod ptu_axis;
pub mod ptu_emulated;
pub mod ptu_unit;
pub mod scene;
pub mod target;
pub mod world;
