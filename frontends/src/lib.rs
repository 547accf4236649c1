//! # ftq-frontends
//!
//! Visual front-ends of ftq behind one [`Frontend`] trait, so that the estimator does not know
//! which camera it runs on (Sun et al., RA-L 2021, Sec. IV; eq. 11-13).
//!
//! | module | what |
//! | --- | --- |
//! | [`image`] | [`GrayImage`] (8-bit gray), PNG loading that rejects non-L8 images |
//! | [`pyramid`] | OpenCV-exact `pyrDown`, reflect-101 padding, Scharr derivatives, [`pyramid::KltPyramid`] |
//! | [`fast`] | FAST-9 with OpenCV's segment test, score and 3x3 NMS (same corner set), grid bucketing |
//! | [`klt`] | OpenCV-compatible pyramidal Lucas-Kanade ([`klt::track`]) and the gyro-aided warped variant ([`klt::track_warped`]) |
//! | [`predict`] | gyro buffer and integration, rotation-predicted pixel and local affine map |
//! | [`ransac`] | gyro-aided 2-point RANSAC |
//! | [`tracker`] | [`tracker::FeatureTracker`]: detection, KLT, forward-backward check, RANSAC, track ids, persistence |
//! | [`event_frame`] | motion-compensated event frames (eq. 11-12) |
//! | [`frontend`] | the [`Frontend`] trait, [`FrameFrontend`], [`EventFrontend`] |
//! | [`triangulation`] | range-based landmark triangulation on the ground plane (eq. 13) |
//! | [`points`] | `x,y` point CSV files (for `ftq track`) |
//!
//! Speed: FAST, the KLT templates and iterations, pyramids and event frames have AVX2 paths
//! chosen at run time, bit-identical to the scalar code (tested; `examples/digest.rs` hashes
//! the outputs of FAST, the tracker, the KLT and event frames for before/after checks).
//!
//! Agreement with OpenCV (tests/opencv_fixtures.rs, fixtures made once with OpenCV 5.1.0):
//! identical FAST corner sets and scores; KLT positions within 1e-6 px (median) of
//! `calcOpticalFlowPyrLK`.

pub mod error;
pub mod event_frame;
pub mod fast;
pub mod frontend;
pub mod image;
pub mod klt;
pub mod points;
pub mod predict;
pub mod pyramid;
pub mod ransac;
pub mod tracker;
pub mod triangulation;

pub use error::FrontendError;
pub use frontend::{EventFrontend, FrameFrontend, Frontend, FrontendInput};
pub use image::GrayImage;
pub use tracker::{FrameObservations, Observation};
