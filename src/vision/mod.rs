//! Vision: camera geometry and finding the target in frames.
//!
//! Pure cores: `geometry` (pixels, rays, distortion, the IK of thesis 6.1),
//! `image` (checked grey-scale views and the pyramid), `ncc` (zero-mean
//! normalised cross-correlation, fast and direct), `tracker` (windowed NCC
//! tracking, thesis 7.3), `scan_detector` (whole-frame coarse-to-fine
//! detection), `target` (scan, then track, then scan again: what a side runs
//! per frame) and `detector` (the simple dark-disc detector). Shells: `task`
//! runs a detector on every frame a camera delivers, `camera` is the camera
//! interface with the recorded backend, `polled` the camera task of a
//! recorded or V4L2 side, `capture_thread` the never-blocking capture thread
//! of a V4L2 camera (over a device trait, tested with a fake device), `setup` what the daemon builds from
//! `side.NAME.camera` and `[vision]`, `image_file` reads
//! frames from files, `cli` is `chameleon vision ...`.

pub(crate) mod camera;
#[cfg(any(test, feature = "camera"))]
pub(crate) mod capture_thread;
pub mod cli;
pub mod detector;
pub(crate) mod frame_recording;
pub mod geometry;
pub mod image;
pub mod image_file;
pub mod ncc;
pub(crate) mod ncc_fft;
pub mod ncc_kernels;
pub(crate) mod polled;
pub mod scan_detector;
pub mod setup;
pub(crate) mod subpixel;
pub mod target;
pub(crate) mod task;
pub mod tracker;
pub(crate) mod triangulate;
#[cfg(feature = "camera")]
pub(crate) mod v4l2;
