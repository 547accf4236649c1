//! The fixed-lag smoother itself: window bookkeeping, graph construction, solve.

use std::collections::VecDeque;
use std::hash::{BuildHasherDefault, Hasher};
use std::sync::Arc;

use ftq_core::camera::{Camera, Extrinsic};
use ftq_core::msg::ImuSample;
use ftq_core::time::Nanos;
use ftq_solver::{
    Factor, FactorGraph, Key, LinearSolverKind, NoiseModel, OptimizerKind, PriorFactor,
    RobustKernel, SE3, SolverError, SolverOptions, Summary, Termination, Values, VectorN, optimize,
};
use nalgebra::{Rotation3, UnitQuaternion, Vector2, Vector3};

use super::config::*;
use super::fast::{FastProblem, FastSummary, FastWorkspace, ImuTerm};
use super::marginal::{LinearPrior, MarginalizationError, marginalize};
use crate::imu::factor::{ImuFactor, ImuInterval, ImuSegment, needs_reintegration};
use crate::imu::{ImuBias, NavState, PreintError};
use crate::priors::{
    GravityDirectionFactor, PositionWorldYawFactor, PositionYawFactor, roll_pitch_of,
};
use crate::range_height::{RangeHeightFactor, height_from_range};
use crate::reprojection::ReprojectionFactor;

/// Hasher for the integer keys of the window's maps (track ids): the splitmix64 finalizer,
/// deterministic and much cheaper than SipHash for a few thousand look-ups per update.
#[derive(Default, Clone, Copy)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        let mut z = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = self.0.rotate_left(8) ^ u64::from(b);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = self.0.rotate_left(29) ^ v;
    }
}

type HashMap<K, V> = std::collections::HashMap<K, V, BuildHasherDefault<IdHasher>>;
type HashSet<K> = std::collections::HashSet<K, BuildHasherDefault<IdHasher>>;

/// One camera frame for [`Smoother::add_frame`].
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    /// Frame time (ns), after the previous frame's.
    pub t_ns: Nanos,
    /// The IMU samples since the previous call, time-ordered. Each sample is held from its own
    /// timestamp to the next sample's (the last one to the frame time; the previous call's last
    /// sample covers the gap from the previous frame to the first new sample).
    pub imu: &'a [ImuSample],
    /// Feature observations `(track id, pixel)`; a track id names one landmark for its life.
    pub observations: &'a [(u64, Vector2<f64>)],
    /// Range reading (m) along `-z_B`, when valid.
    pub range_m: Option<f64>,
    /// Roll and pitch (rad, ZYX) from the attitude filter, when available.
    pub roll_pitch: Option<(f64, f64)>,
}

/// What the landmark initializer is asked about a new track.
#[derive(Debug, Clone, Copy)]
pub struct LandmarkRequest {
    pub track_id: u64,
    pub pixel: Vector2<f64>,
    /// Predicted state of the frame that first sees the track.
    pub state: NavState,
    /// Height above ground `r cos(theta) cos(phi)` of that frame, when the range is valid.
    pub height_m: Option<f64>,
}

/// The estimate after a frame.
#[derive(Debug, Clone)]
pub struct FrameEstimate {
    pub t_ns: Nanos,
    pub state: NavState,
    pub bias: ImuBias,
    pub keyframe: bool,
    /// Whether the window was optimized at this frame (always with
    /// [`SolveSchedule::EveryFrame`]). When false, `state` is the IMU prediction from the
    /// previous frame, `landmarks` / `reprojection_factors` count this frame's observations of
    /// [`Smoother::solved_landmarks`], `range_factors` is 0 and there are no summaries.
    pub solved: bool,
    /// Frames and landmarks in the optimization, and reprojection / range residual counts.
    pub frames: usize,
    pub landmarks: usize,
    pub reprojection_factors: usize,
    pub range_factors: usize,
    /// The solver's report (None for the very first frame when nothing was optimized).
    pub summary: Option<Summary>,
    /// The fast backend's report with its time breakdown (None with the generic backend).
    pub fast_summary: Option<FastSummary>,
    /// Wall time of this update: IMU, keyframe decision, landmark init and window maintenance
    /// (`prepare`); problem construction and optimization (`solve`, which includes
    /// `summary.time_total`); culling (`post`).
    pub time_prepare: std::time::Duration,
    pub time_solve: std::time::Duration,
    pub time_post: std::time::Duration,
}

/// Errors of the smoother.
#[derive(Debug, thiserror::Error)]
pub enum SmootherError {
    #[error("frame time {t_ns} ns is not after the previous frame's {prev_ns} ns")]
    FrameOutOfOrder { t_ns: Nanos, prev_ns: Nanos },
    #[error("IMU sample at {t_ns} ns is before the previous sample at {prev_ns} ns")]
    ImuOutOfOrder { t_ns: Nanos, prev_ns: Nanos },
    #[error("IMU sample at {t_ns} ns is after the frame time {frame_ns} ns")]
    ImuAfterFrame { t_ns: Nanos, frame_ns: Nanos },
    #[error("observation of track {track_id} is not finite")]
    BadObservation { track_id: u64 },
    #[error("track {track_id} is observed twice in one frame")]
    DuplicateTrack { track_id: u64 },
    #[error("no IMU sample covers the time since the previous frame")]
    NoImu,
    #[error(transparent)]
    Imu(#[from] PreintError),
    #[error("solver: {0}")]
    Solver(#[from] SolverError),
    #[error("marginalization: {0}")]
    Marginalization(#[from] MarginalizationError),
    #[error("invalid configuration: {0}")]
    Config(String),
}

#[derive(Debug, Clone)]
struct Frame {
    id: u64,
    t_ns: Nanos,
    state: NavState,
    bias: ImuBias,
    keyframe: bool,
    obs: Vec<(u64, Vector2<f64>)>,
    height: Option<f64>,
    roll_pitch: Option<(f64, f64)>,
    /// IMU from this frame to the next one in the window.
    to_next: Option<ImuSegment>,
}

/// A factor with its noise model.
pub(super) type NoisyFactor = (Box<dyn Factor>, NoiseModel);

/// The IMU segment from the frame at `t_from` to the frame at `t_to`: `last` is the newest IMU
/// sample at or before `t_from` (from the previous batch), `imu` the samples since.
///
/// The samples are point samples of the body rate and specific force, so each interval
/// between consecutive samples `(s_k, s_k+1)` is integrated with their mean (the trapezoidal
/// rule: exact for a rate or force that is linear in time, error `O(dt^2)` per unit time). The
/// sample-and-hold rule (`s_k` over the whole interval) delays the signal by half a sample:
/// with the body rate ramping at `alpha` that is a rate error of `alpha dt / 2` (0.05 rad/s at
/// 200 Hz and 20 rad/s^2, a rotor failure's spin-up), which the window took for a gyro bias
/// and, in closed loop, turned into a constant world-position offset of 4-6 cm (issue 6;
/// estimator/README.md). The partial intervals
/// at the two ends (frame times fall between samples) use the mean of the samples around
/// them; after the newest sample the newest sample is held (no later one is known).
pub(crate) fn imu_segment(
    params: crate::imu::PreintegrationParams,
    bias: ImuBias,
    t_from: Nanos,
    last: Option<ImuSample>,
    imu: &[ImuSample],
    t_to: Nanos,
) -> Result<ImuSegment, SmootherError> {
    let mut seg = ImuSegment::new(params, bias);
    let mut last = last;
    let mut t = t_from;
    for s in imu {
        if let Some(l) = last
            && s.t_ns > t
        {
            seg.push(ImuInterval {
                acc: (l.acc + s.acc) * 0.5,
                gyro: (l.gyro + s.gyro) * 0.5,
                dt: (s.t_ns - t) as f64 * 1e-9,
            })?;
        }
        t = t.max(s.t_ns);
        last = Some(*s);
    }
    let l = last.ok_or(SmootherError::NoImu)?;
    if t_to > t {
        seg.push(ImuInterval {
            acc: l.acc,
            gyro: l.gyro,
            dt: (t_to - t) as f64 * 1e-9,
        })?;
    }
    Ok(seg)
}

impl Frame {
    /// The IMU factor from this frame to `next` (the following frame of the window) over
    /// [`Frame::to_next`], with its noise model; None without IMU data to the next frame.
    fn imu_factor_to(&self, next: &Frame) -> Result<Option<NoisyFactor>, SmootherError> {
        let Some(seg) = &self.to_next else {
            return Ok(None);
        };
        let pim = seg.preintegrated();
        let factor = ImuFactor::new(
            kx(self.id),
            kv(self.id),
            kb(self.id),
            kx(next.id),
            kv(next.id),
            kb(next.id),
            Arc::new(pim.clone()),
        );
        Ok(Some((Box::new(factor), ImuFactor::noise_model(pim)?)))
    }
}
/// Landmarks, reprojection factors and range factors in a solve.
type Counts = (usize, usize, usize);
/// Summaries, counts and the fast backend's pixel errors of a solve.
type SolveOutput = (
    Option<Summary>,
    Option<FastSummary>,
    Counts,
    Option<Vec<f64>>,
);

#[derive(Debug, Clone)]
struct Landmark {
    p: Vector3<f64>,
    p_init: Vector3<f64>,
    /// Scratch: frames of the window that observe it (see `Smoother::count_observations`).
    n_obs: usize,
    /// Scratch: its index in the current solve (`usize::MAX`: not in it).
    slot: usize,
}

/// The pose `T_WB` of a frame state for the solvers, its rotation re-orthonormalized through a
/// unit quaternion (Shepperd's extraction, then normalization: non-iterative; the window's
/// rotations are products of rotations, orthonormal up to rounding, so this only removes
/// accumulated rounding, like [`SE3::new`]'s iterative projection but at a fraction of its cost).
fn pose_of(s: &NavState) -> SE3 {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(s.R_WB));
    SE3 {
        r: q.to_rotation_matrix().into_inner(),
        p: s.p_BinW,
    }
}

fn kx(id: u64) -> Key<SE3> {
    Key::new('x', id)
}
fn kv(id: u64) -> Key<VectorN<3>> {
    Key::new('v', id)
}
fn kb(id: u64) -> Key<VectorN<6>> {
    Key::new('b', id)
}
fn kl(id: u64) -> Key<VectorN<3>> {
    Key::new('l', id)
}

/// The keyframe fixed-lag smoother (see the module docs of [`crate::smoother`]).
#[derive(Clone)]
pub struct Smoother<C: Camera + 'static> {
    config: SmootherConfig,
    camera: Arc<C>,
    extrinsic: Extrinsic,
    frames: VecDeque<Frame>,
    landmarks: HashMap<u64, Landmark>,
    next_id: u64,
    first_id: u64,
    init_state: NavState,
    init_bias: ImuBias,
    /// Frame id, position and rotation the oldest frame is fixed at (drop mode; the fixation
    /// uses the rotation's ZYX yaw or its rotation about world z, see [`FixationMode`]).
    anchor: Option<(u64, Vector3<f64>, nalgebra::Matrix3<f64>)>,
    prior: Option<LinearPrior>,
    last_imu: Option<ImuSample>,
    /// Frames added in a row without a solve ([`SolveSchedule::Keyframes`]).
    unsolved: usize,
    /// A keyframe arrived since the last solve but was deferred by
    /// [`SmootherConfig::min_solve_interval_frames`].
    pending_keyframe: bool,
    /// Buffers of the fast backend, kept across updates.
    workspace: FastWorkspace,
}

impl<C: Camera + 'static> Smoother<C> {
    /// A smoother starting at `initial` (the state of the first frame) with bias `bias`.
    /// A configuration that [`SmootherConfig::validate`] rejects is a
    /// [`SmootherError::Config`].
    pub fn new(
        config: SmootherConfig,
        camera: Arc<C>,
        extrinsic: Extrinsic,
        initial: NavState,
        bias: ImuBias,
    ) -> Result<Self, SmootherError> {
        config.validate()?;
        Ok(Smoother {
            config,
            camera,
            extrinsic,
            frames: VecDeque::new(),
            landmarks: HashMap::default(),
            next_id: 0,
            first_id: 0,
            init_state: initial,
            init_bias: bias,
            anchor: None,
            prior: None,
            last_imu: None,
            unsolved: 0,
            pending_keyframe: false,
            workspace: FastWorkspace::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SmootherConfig {
        &self.config
    }

    /// Switch the solver backend (e.g. to compare the fast and the generic path on one update).
    pub fn set_backend(&mut self, backend: Backend) {
        self.config.solver.backend = backend;
    }

    /// Number of frames in the window.
    pub fn window_len(&self) -> usize {
        self.frames.len()
    }

    /// Landmark estimates currently kept (track id, world position).
    pub fn landmarks(&self) -> impl Iterator<Item = (u64, &Vector3<f64>)> {
        self.landmarks.iter().map(|(k, l)| (*k, &l.p))
    }

    /// Landmarks that were in the last window optimization (track id, world position): those
    /// seen in at least [`LandmarkConfig::min_observations`] window frames then, at their
    /// solved positions. Landmarks initialized since (unsolved, from a predicted state) are not
    /// included.
    pub fn solved_landmarks(&self) -> impl Iterator<Item = (u64, &Vector3<f64>)> {
        self.landmarks
            .iter()
            .filter(|(_, l)| l.slot != usize::MAX)
            .map(|(k, l)| (*k, &l.p))
    }

    /// States of the frames in the window, oldest first: (time, state, bias, keyframe).
    pub fn window_states(&self) -> Vec<(Nanos, NavState, ImuBias, bool)> {
        self.frames
            .iter()
            .map(|f| (f.t_ns, f.state, f.bias, f.keyframe))
            .collect()
    }

    /// Add a frame, solve, return the newest frame's estimate. `init` gives the initial world
    /// position of a new track (range-based triangulation lives in the front-ends; see
    /// [`super::ground_plane_initializer`]); returning `None` skips the track for now (it is
    /// asked again at its next observation).
    pub fn add_frame(
        &mut self,
        input: &FrameInput<'_>,
        init: &mut dyn FnMut(&LandmarkRequest) -> Option<Vector3<f64>>,
    ) -> Result<FrameEstimate, SmootherError> {
        let t_start = std::time::Instant::now();
        self.validate(input)?;
        // 1. IMU segment from the previous frame and the predicted state.
        let (state, bias, segment) = match self.frames.back() {
            None => (self.init_state, self.init_bias, None),
            Some(prev) => {
                let seg = imu_segment(
                    self.config.imu.preintegration,
                    prev.bias,
                    prev.t_ns,
                    self.last_imu,
                    input.imu,
                    input.t_ns,
                )?;
                if seg.preintegrated().is_empty() {
                    return Err(SmootherError::NoImu);
                }
                let pred = seg.preintegrated().predict(&prev.state, &prev.bias);
                (pred, prev.bias, Some(seg))
            }
        };
        if let Some(s) = input.imu.last() {
            self.last_imu = Some(*s);
        }
        if let (Some(seg), Some(prev)) = (segment, self.frames.back_mut()) {
            prev.to_next = Some(seg);
        }
        let id = self.next_id;
        self.next_id += 1;
        if self.frames.is_empty() {
            self.first_id = id;
        }
        let height = self.height_of(input, &state);
        let mut frame = Frame {
            id,
            t_ns: input.t_ns,
            state,
            bias,
            keyframe: false,
            obs: input.observations.to_vec(),
            height,
            roll_pitch: input.roll_pitch,
            to_next: None,
        };
        frame.keyframe = self.is_keyframe(&frame);
        // 2. New landmarks.
        for &(track_id, pixel) in &frame.obs {
            if self.landmarks.contains_key(&track_id) {
                continue;
            }
            let req = LandmarkRequest {
                track_id,
                pixel,
                state,
                height_m: height,
            };
            if let Some(p) = init(&req)
                && p.iter().all(|v| v.is_finite())
            {
                self.landmarks.insert(
                    track_id,
                    Landmark {
                        p,
                        p_init: p,
                        n_obs: 0,
                        slot: usize::MAX,
                    },
                );
            }
        }
        self.frames.push_back(frame);
        // 3. Window maintenance.
        self.shrink_window()?;
        // 4. Re-integrate segments whose start bias moved far.
        let th = self.config.imu.reintegration;
        for f in self.frames.iter_mut() {
            let b = f.bias;
            if let Some(seg) = f.to_next.as_mut()
                && needs_reintegration(seg, &b, &th)
            {
                seg.reintegrate(b);
            }
        }
        // 5. Solve (or, on a non-keyframe with `solve = "keyframes"`, keep the prediction).
        let t_solve = std::time::Instant::now();
        let newest = self.frames.back().expect("frame just added");
        // a keyframe (this one or a deferred one) is solved once the minimum interval passed
        let keyframe_pending = self.pending_keyframe || newest.keyframe;
        let due = keyframe_pending && self.unsolved + 1 >= self.config.min_solve_interval_frames;
        let skip = self.config.solve == SolveSchedule::Keyframes
            && !due
            && self.frames.len() > 1
            && self.unsolved < self.config.max_unsolved_frames;
        // observations of solved landmarks: too few (e.g. right after the start, before a solve
        // had landmarks) and the frame is solved after all
        let n = if skip {
            newest
                .obs
                .iter()
                .filter(|(id, _)| self.landmarks.get(id).is_some_and(|l| l.slot != usize::MAX))
                .count()
        } else {
            0
        };
        if skip && n >= self.config.keyframe.min_tracked {
            self.unsolved += 1;
            self.pending_keyframe = keyframe_pending;
            return Ok(FrameEstimate {
                t_ns: newest.t_ns,
                state: newest.state,
                bias: newest.bias,
                keyframe: newest.keyframe,
                solved: false,
                frames: self.frames.len(),
                landmarks: n,
                reprojection_factors: n,
                range_factors: 0,
                summary: None,
                fast_summary: None,
                time_prepare: t_solve - t_start,
                time_solve: std::time::Duration::ZERO,
                time_post: std::time::Duration::ZERO,
            });
        }
        self.unsolved = 0;
        self.pending_keyframe = false;
        let (summary, fast_summary, counts, pixel_errors) = self.solve()?;
        let t_post = std::time::Instant::now();
        self.cull(pixel_errors.as_deref());
        let newest = self.frames.back().expect("frame just added");
        Ok(FrameEstimate {
            t_ns: newest.t_ns,
            state: newest.state,
            bias: newest.bias,
            keyframe: newest.keyframe,
            solved: true,
            frames: self.frames.len(),
            landmarks: counts.0,
            reprojection_factors: counts.1,
            range_factors: counts.2,
            summary,
            fast_summary,
            time_prepare: t_solve - t_start,
            time_solve: t_post - t_solve,
            time_post: t_post.elapsed(),
        })
    }

    fn validate(&self, input: &FrameInput<'_>) -> Result<(), SmootherError> {
        if let Some(prev) = self.frames.back()
            && input.t_ns <= prev.t_ns
        {
            return Err(SmootherError::FrameOutOfOrder {
                t_ns: input.t_ns,
                prev_ns: prev.t_ns,
            });
        }
        let mut prev_t = self.last_imu.map(|s| s.t_ns);
        for s in input.imu {
            if let Some(p) = prev_t
                && s.t_ns < p
            {
                return Err(SmootherError::ImuOutOfOrder {
                    t_ns: s.t_ns,
                    prev_ns: p,
                });
            }
            if s.t_ns > input.t_ns {
                return Err(SmootherError::ImuAfterFrame {
                    t_ns: s.t_ns,
                    frame_ns: input.t_ns,
                });
            }
            prev_t = Some(s.t_ns);
        }
        let mut seen = HashSet::default();
        for &(track_id, px) in input.observations {
            if !px.iter().all(|v| v.is_finite()) {
                return Err(SmootherError::BadObservation { track_id });
            }
            if !seen.insert(track_id) {
                return Err(SmootherError::DuplicateTrack { track_id });
            }
        }
        Ok(())
    }

    fn height_of(&self, input: &FrameInput<'_>, state: &NavState) -> Option<f64> {
        let rc = &self.config.range_factor;
        let r = input.range_m?;
        if !(r.is_finite() && r >= rc.min_range_m && r <= rc.max_range_m) {
            return None;
        }
        let (roll, pitch) = input
            .roll_pitch
            .unwrap_or_else(|| roll_pitch_of(&state.R_WB));
        Some(height_from_range(r, roll, pitch))
    }

    /// Keyframe test against the newest keyframe (rotation-compensated parallax).
    fn is_keyframe(&self, f: &Frame) -> bool {
        let Some(kf) = self.frames.iter().rev().find(|k| k.keyframe) else {
            return true;
        };
        let kc = &self.config.keyframe;
        if (f.t_ns - kf.t_ns) as f64 * 1e-9 >= kc.max_interval_s {
            return true;
        }
        let kf_obs: HashMap<u64, Vector2<f64>> = kf.obs.iter().cloned().collect();
        let r_bc = self.extrinsic.R_BC;
        // camera(kf) -> camera(f): R_CfW R_WCk
        let r = (f.state.R_WB * r_bc).transpose() * (kf.state.R_WB * r_bc);
        let mut n = 0usize;
        let mut sum = 0.0;
        for (id, px) in &f.obs {
            let Some(pk) = kf_obs.get(id) else { continue };
            let (Some(bk), Some(bf)) = (self.camera.unproject(pk), self.camera.unproject(px))
            else {
                continue;
            };
            n += 1;
            sum += (r * bk).dot(&bf).clamp(-1.0, 1.0).acos();
        }
        if n < kc.min_tracked || (n as f64) < kc.min_tracked_fraction * kf.obs.len() as f64 {
            return true;
        }
        sum / n as f64 >= kc.min_parallax_rad
    }

    fn shrink_window(&mut self) -> Result<(), SmootherError> {
        loop {
            let n_kf = self.frames.iter().filter(|f| f.keyframe).count();
            let n_recent = self.frames.len() - n_kf;
            if n_recent > self.config.window.recent_frames {
                // the oldest non-keyframe (never the newest frame)
                let idx = self
                    .frames
                    .iter()
                    .position(|f| !f.keyframe)
                    .expect("a non-keyframe exists");
                if idx + 1 == self.frames.len() {
                    break;
                }
                self.remove_frame(idx)?;
                continue;
            }
            if n_kf > self.config.window.keyframes {
                let idx = self
                    .frames
                    .iter()
                    .position(|f| f.keyframe)
                    .expect("a keyframe exists");
                self.remove_frame(idx)?;
                continue;
            }
            break;
        }
        self.forget_unobserved();
        Ok(())
    }

    fn remove_frame(&mut self, idx: usize) -> Result<(), SmootherError> {
        if idx > 0 {
            let f = self.frames.remove(idx).expect("index in range");
            let prev = &mut self.frames[idx - 1];
            if let (Some(seg), Some(next)) = (prev.to_next.as_mut(), f.to_next.as_ref()) {
                seg.append(next)?;
            } else {
                prev.to_next = f.to_next;
            }
            return Ok(());
        }
        // the oldest frame leaves
        if self.config.marginalization == Marginalization::Schur && self.frames.len() >= 2 {
            let values = self.values_for_marginalization();
            let factors = self.oldest_frame_factors()?;
            let (f0, f1) = (&self.frames[0], &self.frames[1]);
            let prior = marginalize(
                &factors,
                &values,
                [kx(f0.id).id(), kv(f0.id).id(), kb(f0.id).id()],
                [kx(f1.id).id(), kv(f1.id).id(), kb(f1.id).id()],
            )?;
            self.prior = Some(prior);
        }
        self.frames.pop_front();
        if let Some(f) = self.frames.front() {
            self.anchor = Some((f.id, f.state.p_BinW, f.state.R_WB));
        }
        Ok(())
    }

    fn values_for_marginalization(&self) -> Values {
        let mut v = Values::new();
        for f in self.frames.iter().take(2) {
            v.insert(kx(f.id), SE3::new(f.state.R_WB, f.state.p_BinW));
            v.insert(kv(f.id), f.state.v_BinW);
            v.insert(kb(f.id), f.bias.to_vector());
        }
        v
    }

    /// The oldest frame's non-visual factors: its priors and the IMU factor to the next frame.
    fn oldest_frame_factors(&self) -> Result<Vec<NoisyFactor>, SmootherError> {
        let mut out: Vec<(Box<dyn Factor>, NoiseModel)> = Vec::new();
        let f0 = &self.frames[0];
        let f1 = &self.frames[1];
        self.push_state_priors(f0, &mut out);
        out.extend(f0.imu_factor_to(f1)?);
        Ok(out)
    }

    /// Priors on the oldest frame: initial priors (first frame), the marginal prior, or the
    /// fixation (drop mode), plus the attitude prior.
    fn push_state_priors(&self, f: &Frame, out: &mut Vec<(Box<dyn Factor>, NoiseModel)>) {
        let ip = &self.config.initial_prior;
        if f.id == self.first_id {
            let s = &self.init_state;
            out.push((
                Box::new(PriorFactor::new(kx(f.id), SE3::new(s.R_WB, s.p_BinW))),
                NoiseModel::diagonal(&[
                    ip.sigma_rotation_rad,
                    ip.sigma_rotation_rad,
                    ip.sigma_rotation_rad,
                    ip.sigma_position_m,
                    ip.sigma_position_m,
                    ip.sigma_position_m,
                ]),
            ));
            out.push((
                Box::new(PriorFactor::new(kv(f.id), s.v_BinW)),
                NoiseModel::isotropic(3, ip.sigma_velocity),
            ));
            out.push((
                Box::new(PriorFactor::new(kb(f.id), self.init_bias.to_vector())),
                NoiseModel::diagonal(&[
                    ip.sigma_acc_bias,
                    ip.sigma_acc_bias,
                    ip.sigma_acc_bias,
                    ip.sigma_gyro_bias,
                    ip.sigma_gyro_bias,
                    ip.sigma_gyro_bias,
                ]),
            ));
        } else if let Some(p) = self.prior.as_ref().filter(|p| p.keys()[0] == kx(f.id).id()) {
            let rank = p.rank();
            out.push((Box::new(p.clone()), NoiseModel::unit(rank)));
        } else if self.config.marginalization == Marginalization::Drop {
            let fx = &self.config.fixation;
            if let Some((aid, p0, r0)) = self.anchor
                && aid == f.id
            {
                let sp = fx.sigma_position_m;
                let noise = NoiseModel::diagonal(&[sp, sp, sp, fx.sigma_yaw_rad]);
                match fx.mode {
                    FixationMode::PositionWorldYaw => out.push((
                        Box::new(PositionWorldYawFactor::new(kx(f.id), p0, r0)),
                        noise,
                    )),
                    FixationMode::PositionYaw => out.push((
                        Box::new(PositionYawFactor::new(
                            kx(f.id),
                            p0,
                            crate::priors::yaw_of(&r0),
                        )),
                        noise,
                    )),
                    FixationMode::HoldPose | FixationMode::None => {}
                }
            }
            if fx.bias_sigma_acc > 0.0 && fx.bias_sigma_gyro > 0.0 {
                let (a, g) = (fx.bias_sigma_acc, fx.bias_sigma_gyro);
                out.push((
                    Box::new(PriorFactor::new(kb(f.id), f.bias.to_vector())),
                    NoiseModel::diagonal(&[a, a, a, g, g, g]),
                ));
            }
        }
    }

    /// Set every landmark's `n_obs` to the number of window frames observing it.
    fn count_observations(&mut self) {
        for l in self.landmarks.values_mut() {
            l.n_obs = 0;
        }
        for f in &self.frames {
            for (id, _) in &f.obs {
                if let Some(l) = self.landmarks.get_mut(id) {
                    l.n_obs += 1;
                }
            }
        }
    }

    fn forget_unobserved(&mut self) {
        self.count_observations();
        self.landmarks.retain(|_, l| l.n_obs > 0);
    }

    /// Build the window problem and solve it; returns the summaries and
    /// (landmarks, reprojection factors, range factors).
    #[allow(clippy::type_complexity)]
    /// The fast backend also returns the pixel error of each solved observation at the solution
    /// when it has them (see `FastSolution::pixel_errors`), in the order the observations were
    /// collected (window frames in order, each frame's observations of solved landmarks).
    fn solve(&mut self) -> Result<SolveOutput, SmootherError> {
        let cfg = &self.config;
        // frame-only factors: priors on the oldest frame, attitude priors (the IMU chain is
        // added below, as fixed-size terms for the fast backend or as factors for the generic one)
        let mut frame_factors: Vec<NoisyFactor> = Vec::new();
        self.push_state_priors(&self.frames[0], &mut frame_factors);
        if cfg.attitude_prior.enabled {
            for f in &self.frames {
                if let Some((roll, pitch)) = f.roll_pitch {
                    frame_factors.push((
                        Box::new(GravityDirectionFactor::new(kx(f.id), roll, pitch)),
                        NoiseModel::isotropic(3, cfg.attitude_prior.sigma_rad),
                    ));
                }
            }
        }
        // landmarks with enough observations, numbered in track-id order
        self.count_observations();
        let cfg = &self.config;
        let min_obs = cfg.landmarks.min_observations.max(1);
        let mut ids: Vec<u64> = self
            .landmarks
            .iter()
            .filter(|(_, l)| l.n_obs >= min_obs)
            .map(|(id, _)| *id)
            .collect();
        let cap = cfg.landmarks.max_solved;
        if cap > 0 && ids.len() > cap {
            // the newest frame's landmarks first, then the longest tracks, ties by track id
            let newest = self.frames.back().expect("window not empty");
            let seen: std::collections::HashSet<u64, BuildHasherDefault<IdHasher>> =
                newest.obs.iter().map(|(id, _)| *id).collect();
            ids.sort_unstable_by_key(|id| {
                (
                    !seen.contains(id),
                    std::cmp::Reverse(self.landmarks[id].n_obs),
                    *id,
                )
            });
            ids.truncate(cap);
        }
        ids.sort_unstable();
        for l in self.landmarks.values_mut() {
            l.slot = usize::MAX;
        }
        let mut lm_p = Vec::with_capacity(ids.len());
        let mut lm_init = Vec::with_capacity(ids.len());
        for (i, id) in ids.iter().enumerate() {
            let l = self.landmarks.get_mut(id).expect("counted landmark");
            l.slot = i;
            lm_p.push(l.p);
            lm_init.push(l.p_init);
        }
        let mut obs = Vec::new();
        let mut ranges = Vec::new();
        for (fi, f) in self.frames.iter().enumerate() {
            let mut n_here = 0;
            for (id, px) in &f.obs {
                let Some(li) = self.landmarks.get(id).map(|l| l.slot) else {
                    continue;
                };
                if li == usize::MAX {
                    continue;
                }
                obs.push((fi, li, *px));
                if cfg.range_factor.enabled
                    && let Some(h) = f.height
                    && (cfg.range_factor.max_landmarks_per_frame == 0
                        || n_here < cfg.range_factor.max_landmarks_per_frame)
                {
                    ranges.push((fi, li, h));
                    n_here += 1;
                }
            }
        }
        let counts = (ids.len(), obs.len(), ranges.len());
        let rc = &cfg.reprojection;
        let kernel = match rc.kernel {
            Kernel::Huber => Some(RobustKernel::Huber(rc.kernel_scale_px / rc.sigma_px)),
            Kernel::Cauchy => Some(RobustKernel::Cauchy(rc.kernel_scale_px / rc.sigma_px)),
            Kernel::None => None,
        };
        let hold_pose = cfg.marginalization == Marginalization::Drop
            && cfg.fixation.mode == FixationMode::HoldPose
            && self.frames[0].id != self.first_id;
        let offset = Vector3::from(cfg.range_factor.offset_in_body);
        let fast = cfg.solver.backend == Backend::Fast
            && cfg.solver.optimizer == Optimizer::Dogleg
            && cfg.solver.linear_solver == LinearSolver::Schur
            && !hold_pose;
        let (poses, vels, biases, lms, summary, fast_summary, pixel_errors) = if fast {
            let mut imu = Vec::with_capacity(self.frames.len());
            for (w, a) in self.frames.iter().enumerate().take(self.frames.len() - 1) {
                if let Some(seg) = &a.to_next {
                    imu.push(ImuTerm::new(
                        w,
                        seg.preintegrated(),
                        seg.sqrt_information()?,
                    ));
                }
            }
            let problem = FastProblem {
                frame_keys: self
                    .frames
                    .iter()
                    .map(|f| [kx(f.id).id(), kv(f.id).id(), kb(f.id).id()])
                    .collect(),
                poses: self.frames.iter().map(|f| pose_of(&f.state)).collect(),
                vels: self.frames.iter().map(|f| f.state.v_BinW).collect(),
                biases: self.frames.iter().map(|f| f.bias.to_vector()).collect(),
                frame_factors,
                imu,
                landmarks: lm_p,
                landmark_prior: (cfg.landmarks.prior_sigma_m > 0.0)
                    .then_some((lm_init, cfg.landmarks.prior_sigma_m)),
                obs,
                ranges,
                camera: self.camera.as_ref(),
                extrinsic: self.extrinsic,
                sigma_px: rc.sigma_px,
                kernel,
                behind_penalty_px: rc.behind_penalty_px,
                range_sigma: 1.0 / cfg.range_factor.sqrt_info,
                range_offset: offset,
                max_iterations: cfg.solver.max_iterations,
                initial_trust_radius: cfg.solver.initial_trust_radius,
                function_tolerance: cfg.solver.function_tolerance,
            };
            let sol = problem.solve(&mut self.workspace);
            let s = sol.summary;
            let summary = Summary {
                initial_cost: s.initial_cost,
                final_cost: s.final_cost,
                iterations: s.iterations,
                accepted_steps: s.accepted_steps,
                termination: Termination::MaxIterations,
                time_linearize: s.time_linearize + s.time_cost,
                time_linear_solve: s.time_schur + s.time_factorize + s.time_dogleg,
                time_total: s.time_total,
                num_variables: self.frames.len() * 3 + ids.len(),
                num_parameters: self.frames.len() * 15 + ids.len() * 3,
                num_residuals: counts.1 * 2 + counts.2,
            };
            (
                sol.poses,
                sol.vels,
                sol.biases,
                sol.landmarks,
                summary,
                Some(s),
                sol.pixel_errors,
            )
        } else {
            for w in 0..self.frames.len().saturating_sub(1) {
                let (a, b) = (&self.frames[w], &self.frames[w + 1]);
                frame_factors.extend(a.imu_factor_to(b)?);
            }
            let mut graph = FactorGraph::new();
            let mut values = Values::new();
            for f in &self.frames {
                values.insert(kx(f.id), pose_of(&f.state));
                values.insert(kv(f.id), f.state.v_BinW);
                values.insert(kb(f.id), f.bias.to_vector());
            }
            for (fac, n) in frame_factors {
                graph.add_boxed(fac, n, None);
            }
            if hold_pose {
                graph.hold_constant(kx(self.frames[0].id));
            }
            for id in &ids {
                let l = &self.landmarks[id];
                values.insert(kl(*id), l.p);
                if cfg.landmarks.prior_sigma_m > 0.0 {
                    graph.add(
                        PriorFactor::new(kl(*id), l.p_init),
                        NoiseModel::isotropic(3, cfg.landmarks.prior_sigma_m),
                    );
                }
            }
            for (fi, li, px) in &obs {
                let fac = ReprojectionFactor::new(
                    kx(self.frames[*fi].id),
                    kl(ids[*li]),
                    self.camera.clone(),
                    self.extrinsic,
                    *px,
                )
                .with_behind_penalty(rc.behind_penalty_px);
                graph.add_boxed(Box::new(fac), NoiseModel::isotropic(2, rc.sigma_px), kernel);
            }
            for (fi, li, h) in &ranges {
                graph.add(
                    RangeHeightFactor::new(kx(self.frames[*fi].id), kl(ids[*li]), *h)
                        .with_offset(offset),
                    NoiseModel::isotropic(1, 1.0 / cfg.range_factor.sqrt_info),
                );
            }
            let options = SolverOptions {
                optimizer: match cfg.solver.optimizer {
                    Optimizer::Dogleg => OptimizerKind::Dogleg,
                    Optimizer::LevenbergMarquardt => OptimizerKind::LevenbergMarquardt,
                    Optimizer::GaussNewton => OptimizerKind::GaussNewton,
                },
                linear_solver: match cfg.solver.linear_solver {
                    LinearSolver::Schur if !ids.is_empty() => {
                        LinearSolverKind::Schur { eliminate: 'l' }
                    }
                    LinearSolver::Dense => LinearSolverKind::Dense,
                    _ => LinearSolverKind::SparseCholesky,
                },
                max_iterations: cfg.solver.max_iterations,
                initial_trust_radius: cfg.solver.initial_trust_radius,
                function_tolerance: cfg.solver.function_tolerance,
                ..Default::default()
            };
            let summary = optimize(&graph, &mut values, &options)?;
            let get_pose = |f: &Frame| *values.get(kx(f.id)).expect("pose in values");
            (
                self.frames.iter().map(get_pose).collect(),
                self.frames
                    .iter()
                    .map(|f| *values.get(kv(f.id)).expect("velocity"))
                    .collect(),
                self.frames
                    .iter()
                    .map(|f| *values.get(kb(f.id)).expect("bias"))
                    .collect(),
                ids.iter()
                    .map(|id| *values.get(kl(*id)).expect("landmark"))
                    .collect(),
                summary,
                None,
                None,
            )
        };
        for (k, f) in self.frames.iter_mut().enumerate() {
            f.state.R_WB = poses[k].r;
            f.state.p_BinW = poses[k].p;
            f.state.v_BinW = vels[k];
            f.bias = ImuBias::from_vector(&biases[k]);
        }
        for (id, p) in ids.iter().zip(lms) {
            self.landmarks.get_mut(id).expect("landmark").p = p;
        }
        Ok((Some(summary), fast_summary, counts, pixel_errors))
    }

    /// Remove observations that are behind the camera or far off after the solve. `solved`:
    /// the pixel errors of the solved observations at the solution, in the order of the solve
    /// (see [`Smoother::solve`]); the other observations are projected here.
    fn cull(&mut self, solved: Option<&[f64]>) {
        let max_err = self.config.landmarks.max_reprojection_error_px;
        let cam = self.camera.clone();
        let ext = self.extrinsic;
        let landmarks = &self.landmarks;
        let mut k = 0;
        for f in self.frames.iter_mut() {
            let (r, p) = (f.state.R_WB, f.state.p_BinW);
            f.obs.retain(|(id, px)| {
                let Some(l) = landmarks.get(id) else {
                    return true;
                };
                if let Some(errs) = solved
                    && l.slot != usize::MAX
                {
                    k += 1;
                    return errs[k - 1] <= max_err;
                }
                let pc = ext.body_to_camera(&(r.transpose() * (l.p - p)));
                match cam.project(&pc) {
                    Some(q) => (q - px).norm() <= max_err,
                    None => false,
                }
            });
        }
        debug_assert!(solved.is_none_or(|e| e.len() == k));
        self.forget_unobserved();
    }
}
