//! The simulated head: the world (background, target), the rendered cameras,
//! and the stand-ins for the PTU links.
//!
//! The cores (`target`, `world`, `camera`) are pure and deterministic: state
//! changes only through calls that carry a time. The unit's motion model is
//! the PTU's own (`ptu::motion`), shared with the emulator. The shells
//! (`link`, `camera_task`) are the tasks that stand in, on the simulated head,
//! for the PTU drivers and the camera backends; `ptu_emulated` runs the real
//! driver session against the byte-level emulator in virtual time.
//!
//! Only `head.backend = "sim"` builds anything from here: the graph of the
//! real head holds no simulated world.

pub mod camera;
pub(crate) mod camera_task;
pub(crate) mod link;
pub(crate) mod ptu_emulated;
pub(crate) mod scene;
pub(crate) mod target;
pub mod world;
