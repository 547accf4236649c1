//! The feature tracker shared by the frame and the event front-end: detection, gyro-seeded
//! KLT, forward-backward check, 2-point RANSAC and track bookkeeping.
//!
//! Per image (a camera frame or an event frame):
//! 1. build the padded pyramid ([`KltPyramid`], levels `0..=max_level`; no derivatives, the
//!    warped-patch template of [`track_warped`] takes its own);
//! 2. for every live track, predict its position and local affine map from the gyro rotation
//!    ([`predict_pixel`]), add the residual flow the track had in the last frame (the image
//!    motion the gyro does not explain, mostly the camera's translation, which changes little
//!    between frames: [`TrackerParams::flow_prior`]) and track it with [`track_warped`]; a
//!    track whose last search ended within `coarse_on_demand_px` of its seed is searched on
//!    level 0 only, and again on all levels if that fails or ends far away;
//! 3. track the result back into the previous image (template warped by the inverse rotation;
//!    by default started at the forward start on level 0 only, see [`BackwardPass`]) and drop
//!    tracks whose round trip misses the start by more than `fb_threshold_px`; a persistent
//!    track whose forward result lies within `fb_skip_below_px` of its seed is kept without
//!    the round trip (two independent cues, its own motion and the image, agree);
//! 4. reject outliers with gyro-aided [`two_point_ransac`] on the undistorted bearings;
//! 5. survivors keep their id and grow their length; when fewer than `redetect_below` tracks
//!    remain, FAST corners are detected and bucketed ([`select_bucketed`]) away from existing
//!    tracks, up to `bucket.max_features` tracks, each with a new id;
//! 6. a track is *persistent* once it has been observed in `persistent_after` consecutive
//!    frames (paper: 3); only then it is meant for triangulation.

use crate::error::FrontendError;
use crate::fast::{BucketParams, cell_of, detect, detect_in_cells, select_bucketed};
use crate::image::GrayImage;
use crate::klt::{LkResult, Seed, WarpedParams, track_warped};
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
    /// Coarse pyramid levels on demand: a track whose previous forward result lay within this
    /// distance (px) of its search seed (the gyro prediction, plus the residual flow with
    /// [`Self::flow_prior`]; [`Track::predict_err_px`]) is tracked on level 0 only, started at
    /// the seed; when that fails, or ends more than twice this distance from the seed, it is
    /// tracked again on all levels. `None`: every track
    /// on all levels `0..=klt.max_level`.
    pub coarse_on_demand_px: Option<f64>,
    /// Start each track's search at its gyro prediction plus its residual flow of the last
    /// frame ([`Track::flow_px`]); tracks without one (new) get the per-axis median of the
    /// others'. `false`: at the gyro prediction alone.
    pub flow_prior: bool,
    /// Re-detect only in the cells of the bucketing grid (`bucket.cols x bucket.rows`) that
    /// hold fewer than their share of tracks, `ceil(bucket.max_features / cells)` (FAST runs
    /// on those cells only, [`detect_in_cells`]). `false`: FAST over the whole image, new
    /// corners anywhere away from the tracks (default: on the estimator's spinning flight the
    /// new corners of the sparse cells, near the image edges, were lost sooner: 51 instead of
    /// 32 re-detections in 150 frames, so the whole-image FAST it saves came back).
    pub detect_in_sparse_cells: bool,
    /// A persistent track whose forward result lies within this distance (px) of its seed
    /// (gyro prediction plus residual flow) is kept without the backward pass: the search
    /// ended where the track's own motion of the last frame predicted it, which a wrong match
    /// rarely does, and RANSAC still checks it against the gyro rotation. Default 0.3 px: on
    /// the estimator's spinning log the same ATE at ~20 % less front-end time (crate README).
    /// `None`: every track takes the forward-backward check.
    pub fb_skip_below_px: Option<f64>,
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
            coarse_on_demand_px: Some(1.0),
            flow_prior: true,
            detect_in_sparse_cells: false,
            fb_skip_below_px: Some(0.3),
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
    /// Distance (px) of the last forward KLT result from its search seed (the gyro prediction,
    /// plus the residual flow with [`TrackerParams::flow_prior`]; infinite for a new track): how far the search had to go, which decides whether the next search may
    /// skip the coarse pyramid levels ([`TrackerParams::coarse_on_demand_px`]).
    pub predict_err_px: f64,
    /// Residual flow of the last forward KLT: its result minus the gyro-only prediction (px;
    /// `None` for a new track). The translation of the camera moves the ground's image by
    /// about the same amount from one frame to the next, so with
    /// [`TrackerParams::flow_prior`] it is added to the next gyro prediction.
    pub flow_px: Option<Vector2<f64>>,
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
    /// Kept without the forward-backward check ([`TrackerParams::fb_skip_below_px`]).
    pub fb_skipped: usize,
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
        if let Some(r) = params.coarse_on_demand_px
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(FrontendError::BadParameter {
                name: "coarse_on_demand_px",
                why: format!("must be finite and non-negative, got {r}"),
            });
        }
        if let Some(r) = params.fb_skip_below_px
            && !(r.is_finite() && r >= 0.0)
        {
            return Err(FrontendError::BadParameter {
                name: "fb_skip_below_px",
                why: format!("must be finite and non-negative, got {r}"),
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
        // Gyro-only predictions (for the residual flow of the result).
        let mut gyro_pred = Vec::with_capacity(self.tracks.len());
        let median_flow = if self.params.flow_prior {
            median_flow(&self.tracks)
        } else {
            Vector2::zeros()
        };
        for (i, t) in self.tracks.iter().enumerate() {
            if let Some((p1, a)) = predict_pixel(&self.cam, &r, &t.px) {
                let off = match t.flow_px {
                    Some(f) if self.params.flow_prior => f,
                    _ => median_flow,
                };
                gyro_pred.push(p1);
                seeds.push(Seed {
                    prev: [t.px.x as f32, t.px.y as f32],
                    predicted: [(p1.x + off.x) as f32, (p1.y + off.y) as f32],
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
        let fwd = self.forward(prev, cur, &seeds, &idx, &klt);
        // Backward pass from the tracked positions.
        let mut back_seeds = Vec::with_capacity(seeds.len());
        let mut back_idx = Vec::with_capacity(seeds.len());
        // Forward results accepted without the backward pass (`fb_skip_below_px`).
        let mut passed = Vec::with_capacity(seeds.len());
        for (k, res) in fwd.iter().enumerate() {
            if !res.ok {
                stats.lost_klt += 1;
                continue;
            }
            if let Some(skip) = self.params.fb_skip_below_px {
                let t = &self.tracks[idx[k]];
                let s = &seeds[k];
                let e = (res.pos[0] - s.predicted[0]).hypot(res.pos[1] - s.predicted[1]);
                if t.length >= self.params.persistent_after
                    && t.flow_px.is_some()
                    && (e as f64) < skip
                {
                    passed.push(k);
                    stats.fb_skipped += 1;
                    continue;
                }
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
        let mut cand: Vec<Candidate> = Vec::new();
        for (b, &k) in bwd.iter().zip(&back_idx) {
            let s = &seeds[k];
            let d2 = (b.pos[0] - s.prev[0]).powi(2) + (b.pos[1] - s.prev[1]).powi(2);
            if !b.ok || (d2 as f64) > fb2 {
                stats.lost_fb += 1;
                continue;
            }
            passed.push(k);
        }
        passed.sort_unstable();
        for k in passed {
            let p1 = Vector2::new(fwd[k].pos[0] as f64, fwd[k].pos[1] as f64);
            let margin = 1.0;
            if !self.cam.in_image_margin(&p1, margin) {
                stats.lost_klt += 1;
                continue;
            }
            match self.cam.unproject(&p1) {
                Some(bearing) => {
                    let s = &seeds[k];
                    let e = (fwd[k].pos[0] - s.predicted[0]).hypot(fwd[k].pos[1] - s.predicted[1]);
                    cand.push(Candidate {
                        track: idx[k],
                        px: p1,
                        bearing,
                        predict_err_px: e as f64,
                        flow_px: p1 - gyro_pred[k],
                    })
                }
                None => stats.lost_klt += 1,
            }
        }
        let keep = match &self.params.ransac {
            Some(rp) if cand.len() >= 2 => {
                let b0: Vec<Vector3<f64>> =
                    cand.iter().map(|c| self.tracks[c.track].bearing).collect();
                let b1: Vec<Vector3<f64>> = cand.iter().map(|c| c.bearing).collect();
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
            let t = self.tracks[c.track];
            next.push(Track {
                id: t.id,
                px: c.px,
                bearing: c.bearing,
                length: t.length + 1,
                predict_err_px: c.predict_err_px,
                flow_px: Some(c.flow_px),
            });
        }
        self.tracks = next;
    }

    /// The forward KLT of `seeds` (of the tracks `idx`): every seed on all levels of `klt`,
    /// or, with [`TrackerParams::coarse_on_demand_px`] `r`, the seeds of tracks whose last
    /// prediction error is below `r` on level 0 only, and those of them that fail or end
    /// farther than `2 r` from their prediction again on all levels.
    fn forward(
        &self,
        prev: &KltPyramid,
        cur: &KltPyramid,
        seeds: &[Seed],
        idx: &[usize],
        klt: &WarpedParams,
    ) -> Vec<LkResult> {
        let Some(r) = self
            .params
            .coarse_on_demand_px
            .filter(|_| klt.max_level > 0)
        else {
            return track_warped(prev, cur, seeds, klt);
        };
        let fine: Vec<bool> = idx
            .iter()
            .map(|&i| self.tracks[i].predict_err_px < r)
            .collect();
        let pick = |want: bool| -> Vec<Seed> {
            seeds
                .iter()
                .zip(&fine)
                .filter(|&(_, &f)| f == want)
                .map(|(s, _)| *s)
                .collect()
        };
        let level0 = WarpedParams {
            max_level: 0,
            ..klt.clone()
        };
        let fine_res = track_warped(prev, cur, &pick(true), &level0);
        let full_res = track_warped(prev, cur, &pick(false), klt);
        let far2 = (2.0 * r).powi(2);
        let mut out = Vec::with_capacity(seeds.len());
        let (mut fi, mut ci) = (fine_res.into_iter(), full_res.into_iter());
        let mut retry = Vec::new();
        for (k, &f) in fine.iter().enumerate() {
            let res = if f { fi.next() } else { ci.next() };
            let res = res.expect("one result per seed");
            let s = &seeds[k];
            let d2 = (res.pos[0] - s.predicted[0]).powi(2) + (res.pos[1] - s.predicted[1]).powi(2);
            if f && (!res.ok || d2 as f64 > far2) {
                retry.push(k);
            }
            out.push(res);
        }
        if !retry.is_empty() {
            let again: Vec<Seed> = retry.iter().map(|&k| seeds[k]).collect();
            for (k, res) in retry.into_iter().zip(track_warped(prev, cur, &again, klt)) {
                out[k] = res;
            }
        }
        out
    }

    fn detect(&mut self, img: &GrayImage) -> usize {
        let b = self.params.border_px as u32;
        let (w, h) = (img.width() as u32, img.height() as u32);
        let t = self.params.fast_threshold;
        let all = || detect(img, t, true);
        let raw = if self.params.detect_in_sparse_cells {
            let bp = &self.params.bucket;
            let (cols, rows) = (bp.cols.max(1), bp.rows.max(1));
            let share = bp.max_features.div_ceil(cols * rows);
            let mut count = vec![0usize; cols * rows];
            for tr in &self.tracks {
                let (x, y) = (tr.px.x.max(0.0) as usize, tr.px.y.max(0.0) as usize);
                let (cx, cy) = cell_of(x, y, cols, rows, w as usize, h as usize);
                count[cy * cols + cx] += 1;
            }
            let allowed: Vec<bool> = count.iter().map(|&n| n < share).collect();
            detect_in_cells(img, t, true, cols, rows, &allowed).unwrap_or_else(all)
        } else {
            all()
        };
        let corners: Vec<_> = raw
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
                    predict_err_px: f64::INFINITY,
                    flow_px: None,
                });
                self.next_id += 1;
                added += 1;
            }
        }
        added
    }
}

/// A track that passed the KLT and the forward-backward check, before RANSAC.
struct Candidate {
    /// Index into the tracks.
    track: usize,
    px: Vector2<f64>,
    bearing: Vector3<f64>,
    /// Distance of the forward result from the seed's prediction (px).
    predict_err_px: f64,
    /// Forward result minus the gyro-only prediction (px).
    flow_px: Vector2<f64>,
}

/// Per-axis median of the tracks' residual flows ([`Track::flow_px`]); zero when none has one.
fn median_flow(tracks: &[Track]) -> Vector2<f64> {
    let mut xs: Vec<f64> = tracks
        .iter()
        .filter_map(|t| t.flow_px.map(|f| f.x))
        .collect();
    let mut ys: Vec<f64> = tracks
        .iter()
        .filter_map(|t| t.flow_px.map(|f| f.y))
        .collect();
    if xs.is_empty() {
        return Vector2::zeros();
    }
    let mid = xs.len() / 2;
    let (_, x, _) = xs.select_nth_unstable_by(mid, f64::total_cmp);
    let x = *x;
    let (_, y, _) = ys.select_nth_unstable_by(mid, f64::total_cmp);
    Vector2::new(x, *y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::camera::reference_frame_camera;

    /// Random cell values on a 7 px grid, bilinearly interpolated (corners at the cell
    /// junctions), seen shifted by `(tx, ty)` px.
    fn shifted(tx: f64, ty: f64) -> GrayImage {
        let cell = |i: i64, j: i64| -> f64 {
            let h = (i.wrapping_mul(73_856_093) ^ j.wrapping_mul(19_349_663)) as u64;
            (Rng::new(h).below(256)) as f64
        };
        GrayImage::from_fn(376, 240, |x, y| {
            let (u, v) = ((x as f64 - tx) / 7.0, (y as f64 - ty) / 7.0);
            let (i, j) = (u.floor(), v.floor());
            let (a, b) = (u - i, v - j);
            let (i, j) = (i as i64, j as i64);
            let s = cell(i, j) * (1.0 - a) * (1.0 - b)
                + cell(i + 1, j) * a * (1.0 - b)
                + cell(i, j + 1) * (1.0 - a) * b
                + cell(i + 1, j + 1) * a * b;
            s.round() as u8
        })
    }

    /// Per frame: the live tracks, the total shift, the counters.
    type Shifts = (Vec<Vec<Track>>, Vec<(f64, f64)>, Vec<TrackStats>);

    /// Frames shifted by `steps` (px per frame, after a first unshifted one) through a
    /// tracker without a gyro.
    fn run_shifts(params: TrackerParams, steps: &[(f64, f64)]) -> Shifts {
        let cam = AnyCamera::from_info(&reference_frame_camera()).unwrap();
        let mut tr = FeatureTracker::new(cam, params).unwrap();
        let (mut tx, mut ty) = (0.0, 0.0);
        let mut out = vec![];
        let mut at = vec![];
        let mut stats = vec![];
        for (k, s) in std::iter::once(&(0.0, 0.0)).chain(steps).enumerate() {
            (tx, ty) = (tx + s.0, ty + s.1);
            let o = tr
                .process(&shifted(tx, ty), k as i64 * 20_000_000, None)
                .unwrap();
            out.push(tr.tracks().to_vec());
            at.push((tx, ty));
            stats.push(o.stats);
        }
        (out, at, stats)
    }

    #[test]
    fn residual_flow_seeds_and_coarse_levels_on_demand_track_a_drift() {
        // 5.8 px per frame (beyond the default's 2 x 1 px of level-0-only searches), then a
        // change of 4.2 px in the flow: the level-0 searches seeded with the old flow fail
        // or end far from it and are searched again on both levels.
        let steps = [
            (5.0, -3.0),
            (5.0, -3.0),
            (5.0, -3.0),
            (2.0, 0.0),
            (2.0, 0.0),
        ];
        let (frames, at, stats) = run_shifts(TrackerParams::default(), &steps);
        let first: std::collections::HashMap<u64, Vector2<f64>> =
            frames[0].iter().map(|t| (t.id, t.px)).collect();
        assert!(first.len() >= 70, "{} corners", first.len());
        for (k, tracks) in frames.iter().enumerate().skip(1) {
            let old: Vec<&Track> = tracks
                .iter()
                .filter(|t| first.contains_key(&t.id))
                .collect();
            assert!(
                old.len() * 10 >= first.len() * 8,
                "frame {k}: {} of {}",
                old.len(),
                first.len()
            );
            let mut err: Vec<f64> = old
                .iter()
                .map(|t| (t.px - first[&t.id] - Vector2::new(at[k].0, at[k].1)).norm())
                .collect();
            err.sort_by(f64::total_cmp);
            assert!(
                err[err.len() / 2] < 0.1,
                "frame {k}: median error {}",
                err[err.len() / 2]
            );
            // No gyro: the residual flow is the whole shift of the frame.
            let step = Vector2::new(steps[k - 1].0, steps[k - 1].1);
            let off = old
                .iter()
                .map(|t| t.flow_px.expect("a tracked track has a residual flow"))
                .filter(|f| (f - step).norm() > 0.1)
                .count();
            assert!(
                off * 20 <= old.len(),
                "frame {k}: {off} of {} flows off",
                old.len()
            );
            // Seeded by the residual flow: the constant drift is predicted to within the
            // tracking noise (frames 2, 3 and 5), the change of frame 4 (|(3, -3)| px) is not;
            // frame 1's new tracks are seeded with no flow (the whole |(5, -3)| px).
            let mut pe: Vec<f64> = old.iter().map(|t| t.predict_err_px).collect();
            pe.sort_by(f64::total_cmp);
            let med = pe[pe.len() / 2];
            match k {
                2 | 3 | 5 => assert!(med < 0.2, "frame {k}: prediction error {med}"),
                4 => assert!(
                    (med - 4.24).abs() < 0.3,
                    "frame {k}: prediction error {med}"
                ),
                _ => assert!(
                    (med - 5.83).abs() < 0.3,
                    "frame {k}: prediction error {med}"
                ),
            }
        }
        assert!(
            frames[0]
                .iter()
                .all(|t| t.predict_err_px.is_infinite() && t.flow_px.is_none())
        );
        // Persistent (3 frames) tracks predicted to within 0.3 px skip the backward pass:
        // from frame 3 on while the drift holds, not at its change (frame 4), again after it.
        let skipped: Vec<usize> = stats.iter().map(|s| s.fb_skipped).collect();
        assert_eq!(&skipped[..3], &[0, 0, 0], "{skipped:?}");
        assert!(skipped[3] * 10 >= frames[3].len() * 8, "{skipped:?}");
        assert_eq!(skipped[4], 0, "{skipped:?}");
        assert!(skipped[5] * 10 >= frames[5].len() * 8, "{skipped:?}");
        // The same tracks and pixels to within the tracking noise as searching every track on
        // both levels from the gyro (here: identity) prediction, with the backward pass.
        let (plain, _, plain_stats) = run_shifts(
            TrackerParams {
                flow_prior: false,
                coarse_on_demand_px: None,
                fb_skip_below_px: None,
                ..TrackerParams::default()
            },
            &steps,
        );
        let last: std::collections::HashMap<u64, Vector2<f64>> =
            plain[5].iter().map(|t| (t.id, t.px)).collect();
        let common: Vec<f64> = frames[5]
            .iter()
            .filter_map(|t| last.get(&t.id).map(|p| (p - t.px).norm()))
            .collect();
        assert!(
            common.len() * 10 >= last.len() * 9,
            "{} of {}",
            common.len(),
            last.len()
        );
        assert!(common.iter().all(|&d| d < 0.05), "{common:?}");
        assert!(plain_stats.iter().all(|s| s.fb_skipped == 0));
    }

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
            TrackerParams {
                coarse_on_demand_px: Some(f64::NAN),
                ..TrackerParams::default()
            },
            TrackerParams {
                coarse_on_demand_px: Some(-1.0),
                ..TrackerParams::default()
            },
            TrackerParams {
                fb_skip_below_px: Some(f64::NAN),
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
