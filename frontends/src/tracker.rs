//! The feature tracker shared by the frame and the event front-end: detection, gyro-seeded
//! KLT, forward-backward check, 2-point RANSAC and track bookkeeping.
//!
//! Per image (a camera frame or an event frame):
//! 1. build the padded pyramid ([`KltPyramid`], levels `0..=max_level`; no derivatives, the
//!    warped-patch template of [`track_warped`] takes its own);
//! 2. for every live track, predict its position and local affine map from the gyro rotation
//!    ([`predict_pixel`]) and track it with [`track_warped`];
//! 3. track the result back into the previous image (template warped by the inverse rotation;
//!    by default started at the forward start on level 0 only, see [`BackwardPass`]) and drop
//!    tracks whose round trip misses the start by more than `fb_threshold_px`;
//! 4. reject outliers with gyro-aided [`two_point_ransac`] on the undistorted bearings;
//! 5. survivors keep their id and grow their length; when fewer than `redetect_below` tracks
//!    remain, FAST corners are detected and bucketed ([`select_bucketed`]) away from existing
//!    tracks, up to `bucket.max_features` tracks, each with a new id;
//! 6. a track is *persistent* once it has been observed in `persistent_after` consecutive
//!    frames (paper: 3); only then it is meant for triangulation.

use crate::error::FrontendError;
use crate::fast::{BucketParams, detect, select_bucketed};
use crate::image::GrayImage;
use crate::klt::{Seed, WarpedParams, track_warped};
use crate::predict::predict_pixel;
use crate::pyramid::KltPyramid;
use crate::ransac::{RansacParams, two_point_ransac};
use ftq_core::camera::{AnyCamera, Camera};
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;
use nalgebra::{Matrix3, Vector2, Vector3};

/// Settings of [`FeatureTracker`] (defaults: the paper's front-end).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerParams {
    /// FAST threshold (paper: 18).
    pub fast_threshold: u8,
    /// Bucketing grid and feature cap (paper: 100 features).
    pub bucket: BucketParams,
    /// KLT windows and pyramid (paper: 2 levels, 24 and 16 px; 30 iterations, 0.01 px steps
    /// on level 0 and 0.05 px on level 1).
    pub klt: WarpedParams,
    /// Forward-backward round-trip tolerance (px).
    pub fb_threshold_px: f64,
    /// Convergence tolerance (px) of the backward pass's iterations (the forward pass uses
    /// `klt.epsilon`). The round trip is only compared with `fb_threshold_px`, so it need not
    /// converge to `klt.epsilon`: 0.05 px (default) instead of 0.01 px saves ~5 % of
    /// `tracker_spin_22rad_s` and moves few decisions (synthetic 20 rad/s test: the same
    /// median error and survival).
    pub fb_epsilon_px: f64,
    /// How the backward pass of the forward-backward check runs.
    pub backward: BackwardPass,
    /// RANSAC settings; `None` disables outlier rejection.
    pub ransac: Option<RansacParams>,
    /// Re-detect when fewer tracks than this survive.
    pub redetect_below: usize,
    /// Consecutive observations after which a track is persistent (paper: 3).
    pub persistent_after: u32,
    /// Minimum distance of a new corner from the image border (px).
    pub border_px: usize,
    /// Seed of the RANSAC sampler.
    pub seed: u64,
}

impl Default for TrackerParams {
    fn default() -> Self {
        TrackerParams {
            fast_threshold: 18,
            bucket: BucketParams::default(),
            // Levels above 0 stop at 0.05 px steps (0.1 px of level 0, which refines them to
            // `epsilon` 0.01 px): ~4 % of `tracker_spin_22rad_s`; synthetic 20 rad/s median
            // error 0.075 -> 0.074 px frames, 0.150 -> 0.153 px events, same survival.
            klt: WarpedParams {
                coarse_epsilon: Some(0.05),
                ..WarpedParams::default()
            },
            fb_threshold_px: 0.5,
            fb_epsilon_px: 0.05,
            backward: BackwardPass::default(),
            ransac: Some(RansacParams::default()),
            redetect_below: 70,
            persistent_after: 3,
            border_px: 8,
            seed: 5,
        }
    }
}

/// The backward pass of the forward-backward check (step 3 of the module docs).
///
/// Every variant uses the same template: the current image around the forward result, warped
/// by the inverse gyro rotation's affine map. They differ in the start of the search and the
/// pyramid levels:
/// - [`BackwardPass::FromStart`] (default) starts at the forward pass's start point and searches
///   only levels `0..=max_level`, as VINS-Mono's `flow_back` does (`calcOpticalFlowPyrLK` back
///   with `OPTFLOW_USE_INITIAL_FLOW`, the initial points being the forward start, and fewer
///   levels than the forward pass). The coarse level's template and iterations are skipped
///   (level 0 then takes about as many iterations as before, 2.5 on average in the estimator
///   bench), so the backward pass costs about 60 % of the forward one (it was about 95 %). The kept tracks' positions are the
///   forward results either way; only borderline round trips near `fb_threshold_px` can be
///   decided differently from [`BackwardPass::Independent`].
/// - [`BackwardPass::Independent`] starts at the inverse-gyro prediction of the forward result
///   and searches all levels of the forward pass (Kalal et al. 2010's independent round trip;
///   the tracker's behaviour before 2026-12-13).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackwardPass {
    /// Start at the forward start; pyramid levels `0..=max_level` (capped at the forward's).
    FromStart { max_level: usize },
    /// Start at the inverse-gyro prediction; the forward pass's levels.
    Independent,
}

impl Default for BackwardPass {
    fn default() -> Self {
        BackwardPass::FromStart { max_level: 0 }
    }
}

/// One live feature track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Stable id, unique over the tracker's lifetime.
    pub id: u64,
    /// Current pixel position.
    pub px: Vector2<f64>,
    /// Undistorted unit bearing in the camera frame.
    pub bearing: Vector3<f64>,
    /// Number of consecutive frames it has been observed in (1 when new).
    pub length: u32,
}

/// One observation handed to the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub track_id: u64,
    /// Pixel (distorted image coordinates).
    pub px: Vector2<f64>,
    /// Undistorted unit bearing in the camera frame.
    pub bearing: Vector3<f64>,
    /// Observed in at least `persistent_after` consecutive frames.
    pub persistent: bool,
    /// Consecutive frames observed so far.
    pub length: u32,
}

/// Per-frame counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackStats {
    /// Tracks that entered this frame.
    pub attempted: usize,
    /// Lost in KLT (window left the image, too little texture, no prediction).
    pub lost_klt: usize,
    /// Rejected by the forward-backward check.
    pub lost_fb: usize,
    /// Rejected by RANSAC.
    pub lost_ransac: usize,
    /// New tracks from detection.
    pub added: usize,
}

/// The output of a front-end for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameObservations {
    /// Frame time (image mid-exposure, or the event frame's reference time).
    pub t_ns: Nanos,
    pub observations: Vec<Observation>,
    pub stats: TrackStats,
}

/// The frame-to-frame tracker (see the module docs).
#[derive(Debug)]
pub struct FeatureTracker {
    cam: AnyCamera,
    params: TrackerParams,
    prev: Option<KltPyramid>,
    /// The pyramid before `prev`, kept so that its buffers are reused for the next image.
    spare: Option<KltPyramid>,
    tracks: Vec<Track>,
    next_id: u64,
    rng: Rng,
}

impl FeatureTracker {
    /// A tracker for images of `cam`.
    pub fn new(cam: AnyCamera, params: TrackerParams) -> Result<Self, FrontendError> {
        if params.klt.windows.iter().any(|&w| w < 3) || params.klt.windows.is_empty() {
            return Err(FrontendError::BadParameter {
                name: "klt.windows",
                why: "every window must be at least 3 px".into(),
            });
        }
        if params.fb_epsilon_px.is_nan() || params.fb_epsilon_px < 0.0 {
            return Err(FrontendError::BadParameter {
                name: "fb_epsilon_px",
                why: format!("must be non-negative, got {}", params.fb_epsilon_px),
            });
        }
        if params.fb_threshold_px.is_nan() || params.fb_threshold_px <= 0.0 {
            return Err(FrontendError::BadParameter {
                name: "fb_threshold_px",
                why: format!("must be positive, got {}", params.fb_threshold_px),
            });
        }
        let rng = Rng::new(params.seed);
        Ok(FeatureTracker {
            cam,
            params,
            prev: None,
            spare: None,
            tracks: Vec::new(),
            next_id: 0,
            rng,
        })
    }

    /// The camera model.
    pub fn camera(&self) -> &AnyCamera {
        &self.cam
    }
    /// The settings.
    pub fn params(&self) -> &TrackerParams {
        &self.params
    }
    /// Live tracks.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Forget all tracks and the previous image.
    pub fn reset(&mut self) {
        self.prev = None;
        self.tracks.clear();
    }

    /// Process the next image; `r_c1c0` is the camera rotation from the previous image to this
    /// one (`None`: no gyro, identity prediction).
    pub fn process(
        &mut self,
        img: &GrayImage,
        t_ns: Nanos,
        r_c1c0: Option<&Matrix3<f64>>,
    ) -> Result<FrameObservations, FrontendError> {
        let (cw, ch) = (self.cam.width() as usize, self.cam.height() as usize);
        if (img.width(), img.height()) != (cw, ch) {
            return Err(FrontendError::WrongSize {
                got_w: img.width(),
                got_h: img.height(),
                want_w: cw,
                want_h: ch,
            });
        }
        // Built once per image; it is the template pyramid of the next step. No derivatives:
        // the warped-patch template of `track_warped` takes its own (also for seeds with
        // A = I, i.e. without a gyro rotation); with the row pairs its reads use.
        let (ml, win) = (self.params.klt.max_level, self.params.klt.max_window());
        let pyr = match self.spare.take() {
            Some(mut p) => {
                p.rebuild_warped(img, ml, win);
                p
            }
            None => KltPyramid::new_warped(img, ml, win),
        };
        let mut stats = TrackStats::default();
        if let Some(prev) = self.prev.take() {
            self.track_into(&prev, &pyr, r_c1c0, &mut stats);
            self.spare = Some(prev);
        } else {
            self.tracks.clear();
        }
        if self.tracks.len() < self.params.redetect_below {
            stats.added = self.detect(img);
        }
        self.prev = Some(pyr);
        let pa = self.params.persistent_after;
        Ok(FrameObservations {
            t_ns,
            observations: self
                .tracks
                .iter()
                .map(|t| Observation {
                    track_id: t.id,
                    px: t.px,
                    bearing: t.bearing,
                    persistent: t.length >= pa,
                    length: t.length,
                })
                .collect(),
            stats,
        })
    }

    fn track_into(
        &mut self,
        prev: &KltPyramid,
        cur: &KltPyramid,
        r_c1c0: Option<&Matrix3<f64>>,
        stats: &mut TrackStats,
    ) {
        let r = r_c1c0.copied().unwrap_or_else(Matrix3::identity);
        let rt = r.transpose();
        stats.attempted = self.tracks.len();
        let mut seeds = Vec::with_capacity(self.tracks.len());
        let mut idx = Vec::with_capacity(self.tracks.len());
        for (i, t) in self.tracks.iter().enumerate() {
            if let Some((p1, a)) = predict_pixel(&self.cam, &r, &t.px) {
                seeds.push(Seed {
                    prev: [t.px.x as f32, t.px.y as f32],
                    predicted: [p1.x as f32, p1.y as f32],
                    affine: [
                        [a[(0, 0)] as f32, a[(0, 1)] as f32],
                        [a[(1, 0)] as f32, a[(1, 1)] as f32],
                    ],
                });
                idx.push(i);
            }
        }
        stats.lost_klt += self.tracks.len() - seeds.len();
        // The tracker reads only the status and position of a KLT result, not its error.
        let klt = WarpedParams {
            final_error: false,
            ..self.params.klt.clone()
        };
        let fwd = track_warped(prev, cur, &seeds, &klt);
        // Backward pass from the tracked positions.
        let mut back_seeds = Vec::with_capacity(seeds.len());
        let mut back_idx = Vec::with_capacity(seeds.len());
        for (k, res) in fwd.iter().enumerate() {
            if !res.ok {
                stats.lost_klt += 1;
                continue;
            }
            let p1 = Vector2::new(res.pos[0] as f64, res.pos[1] as f64);
            match predict_pixel(&self.cam, &rt, &p1) {
                Some((p0, a)) => {
                    let predicted = match self.params.backward {
                        BackwardPass::FromStart { .. } => seeds[k].prev,
                        BackwardPass::Independent => [p0.x as f32, p0.y as f32],
                    };
                    back_seeds.push(Seed {
                        prev: res.pos,
                        predicted,
                        affine: [
                            [a[(0, 0)] as f32, a[(0, 1)] as f32],
                            [a[(1, 0)] as f32, a[(1, 1)] as f32],
                        ],
                    });
                    back_idx.push(k);
                }
                None => stats.lost_klt += 1,
            }
        }
        let klt = WarpedParams {
            epsilon: self.params.fb_epsilon_px,
            ..klt
        };
        let bwd = match self.params.backward {
            BackwardPass::FromStart { max_level } => {
                let klt = WarpedParams {
                    max_level: max_level.min(self.params.klt.max_level),
                    ..klt
                };
                track_warped(cur, prev, &back_seeds, &klt)
            }
            BackwardPass::Independent => track_warped(cur, prev, &back_seeds, &klt),
        };
        let fb2 = self.params.fb_threshold_px * self.params.fb_threshold_px;
        let mut cand: Vec<(usize, Vector2<f64>, Vector3<f64>)> = Vec::new();
        for (b, &k) in bwd.iter().zip(&back_idx) {
            let s = &seeds[k];
            let d2 = (b.pos[0] - s.prev[0]).powi(2) + (b.pos[1] - s.prev[1]).powi(2);
            if !b.ok || (d2 as f64) > fb2 {
                stats.lost_fb += 1;
                continue;
            }
            let p1 = Vector2::new(fwd[k].pos[0] as f64, fwd[k].pos[1] as f64);
            let margin = 1.0;
            if !self.cam.in_image_margin(&p1, margin) {
                stats.lost_klt += 1;
                continue;
            }
            match self.cam.unproject(&p1) {
                Some(bearing) => cand.push((idx[k], p1, bearing)),
                None => stats.lost_klt += 1,
            }
        }
        let keep = match &self.params.ransac {
            Some(rp) if cand.len() >= 2 => {
                let b0: Vec<Vector3<f64>> = cand.iter().map(|c| self.tracks[c.0].bearing).collect();
                let b1: Vec<Vector3<f64>> = cand.iter().map(|c| c.2).collect();
                two_point_ransac(&b0, &b1, &r, rp, &mut self.rng)
            }
            _ => vec![true; cand.len()],
        };
        let mut next = Vec::with_capacity(cand.len());
        for (c, k) in cand.into_iter().zip(keep) {
            if !k {
                stats.lost_ransac += 1;
                continue;
            }
            let t = self.tracks[c.0];
            next.push(Track {
                id: t.id,
                px: c.1,
                bearing: c.2,
                length: t.length + 1,
            });
        }
        self.tracks = next;
    }

    fn detect(&mut self, img: &GrayImage) -> usize {
        let b = self.params.border_px as u32;
        let (w, h) = (img.width() as u32, img.height() as u32);
        let corners: Vec<_> = detect(img, self.params.fast_threshold, true)
            .into_iter()
            .filter(|c| c.x >= b && c.y >= b && c.x + b < w && c.y + b < h)
            .collect();
        let existing: Vec<[f64; 2]> = self.tracks.iter().map(|t| [t.px.x, t.px.y]).collect();
        let mut bp = self.params.bucket;
        bp.max_features = bp.max_features.saturating_sub(self.tracks.len());
        let chosen = select_bucketed(&corners, img.width(), img.height(), &existing, &bp);
        let mut added = 0;
        for c in chosen {
            let px = Vector2::new(c.x as f64, c.y as f64);
            if let Some(bearing) = self.cam.unproject(&px) {
                self.tracks.push(Track {
                    id: self.next_id,
                    px,
                    bearing,
                    length: 1,
                });
                self.next_id += 1;
                added += 1;
            }
        }
        added
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::camera::reference_frame_camera;

    #[test]
    fn bad_parameters_are_errors() {
        let cam = || AnyCamera::from_info(&reference_frame_camera()).unwrap();
        for p in [
            TrackerParams {
                fb_epsilon_px: f64::NAN,
                ..TrackerParams::default()
            },
            TrackerParams {
                fb_epsilon_px: -0.1,
                ..TrackerParams::default()
            },
            TrackerParams {
                fb_threshold_px: 0.0,
                ..TrackerParams::default()
            },
        ] {
            assert!(matches!(
                FeatureTracker::new(cam(), p),
                Err(FrontendError::BadParameter { .. })
            ));
        }
        assert!(FeatureTracker::new(cam(), TrackerParams::default()).is_ok());
    }
}
