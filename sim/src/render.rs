//! Rendering shared by both cameras: a precomputed bearing table, camera poses interpolated
//! from the simulated trajectory, ray / ground-plane intersection and the pixel footprint that
//! selects the texture's mip level.
//!
//! For pixel `(u, v)` the table stores the unit bearing `b_C = unproject(u, v)` (so the lens
//! distortion is exact and costs nothing per frame) and the pixel's angular size
//! `alpha = sqrt(|b(u+1/2) - b(u-1/2)| |b(v+1/2) - b(v-1/2)|)` (rad). At camera pose
//! `(R_WC, p_CinW)` the ray `d = R_WC b_C` meets the ground `z = 0` at `X = p + t d` with
//! `t = -p_z / d_z` (for `d_z < 0`); its footprint on the ground is about `t alpha` across and
//! `t alpha / cos(i)` along (incidence `cos(i) = -d_z`), and the texture is read at the level
//! whose texel is the geometric mean `t alpha / sqrt(cos(i))`. Rays that miss the ground (above
//! the horizon) see the texture's mean (its limit for an infinitely large footprint).

use crate::error::{SimError, invalid};
use crate::world::Texture;
use ftq_core::camera::{AnyCamera, Camera, Extrinsic};
use ftq_core::msg::CameraInfo;
use ftq_core::time::Nanos;
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// One body pose of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(non_snake_case)]
pub struct BodyPose {
    pub t_ns: Nanos,
    pub p_BinW: Vector3<f64>,
    pub q_WB: UnitQuaternion<f64>,
}

/// The recent trajectory, for rendering exposures and event-camera samples at any time in the
/// past `keep_ns` (linear interpolation of position, slerp of attitude between recorded poses).
#[derive(Debug, Clone)]
pub struct PoseHistory {
    poses: VecDeque<BodyPose>,
    keep_ns: Nanos,
}

impl PoseHistory {
    /// A history keeping at least `keep_ns` of past poses.
    pub fn new(keep_ns: Nanos) -> Self {
        PoseHistory {
            poses: VecDeque::new(),
            keep_ns,
        }
    }

    /// Append a pose (times must not decrease; an equal time replaces the last pose).
    pub fn push(&mut self, pose: BodyPose) {
        if let Some(last) = self.poses.back_mut() {
            if pose.t_ns < last.t_ns {
                return;
            }
            if pose.t_ns == last.t_ns {
                *last = pose;
                return;
            }
        }
        self.poses.push_back(pose);
        while self.poses.len() > 2 && self.poses[1].t_ns < pose.t_ns - self.keep_ns {
            self.poses.pop_front();
        }
    }

    /// Latest time.
    pub fn last_t(&self) -> Option<Nanos> {
        self.poses.back().map(|p| p.t_ns)
    }

    /// Earliest time kept.
    pub fn first_t(&self) -> Option<Nanos> {
        self.poses.front().map(|p| p.t_ns)
    }

    /// Times of the recorded poses strictly inside `(t0, t1)`.
    pub fn times_between(&self, t0: Nanos, t1: Nanos) -> impl Iterator<Item = Nanos> + '_ {
        self.poses
            .iter()
            .map(|p| p.t_ns)
            .filter(move |&t| t > t0 && t < t1)
    }

    /// The pose at `t_ns` (clamped to the kept span).
    pub fn at(&self, t_ns: Nanos) -> Option<BodyPose> {
        let n = self.poses.len();
        if n == 0 {
            return None;
        }
        if t_ns <= self.poses[0].t_ns {
            return Some(BodyPose {
                t_ns,
                ..self.poses[0]
            });
        }
        if t_ns >= self.poses[n - 1].t_ns {
            return Some(BodyPose {
                t_ns,
                ..self.poses[n - 1]
            });
        }
        let k = self.poses.partition_point(|p| p.t_ns <= t_ns);
        let (a, b) = (&self.poses[k - 1], &self.poses[k]);
        let s = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
        Some(BodyPose {
            t_ns,
            p_BinW: a.p_BinW + (b.p_BinW - a.p_BinW) * s,
            q_WB: a.q_WB.slerp(&b.q_WB, s),
        })
    }
}

/// A camera pose in the world, in the form the inner loops use.
#[derive(Debug, Clone, Copy)]
pub struct RayPose {
    /// `R_WC` row-major in f32.
    pub r: [f32; 9],
    /// Camera centre, wrapped into the texture period in x and y (f32 keeps texel precision).
    pub p: [f32; 3],
}

/// Camera geometry: model, extrinsic and the per-pixel bearing table.
#[derive(Debug, Clone)]
pub struct CameraGeometry {
    pub info: CameraInfo,
    pub model: AnyCamera,
    pub extrinsic: Extrinsic,
    /// Unit bearings in camera axes, row-major; `[0, 0, 0]` for pixels that cannot be unprojected.
    pub bearings: Vec<[f32; 3]>,
    /// Angular size of each pixel (rad).
    pub pixel_angle: Vec<f32>,
    /// Probe pixels (grid incl. corners) for the image-motion estimate, and their
    /// (unnormalized) unprojections.
    probes: Vec<Vector2<f64>>,
    probe_bc: Vec<Option<Vector3<f64>>>,
}

impl CameraGeometry {
    /// Build the bearing table of a calibration.
    pub fn new(info: &CameraInfo) -> Result<Self, SimError> {
        let model = AnyCamera::from_info(info).map_err(|e| invalid("camera", e.to_string()))?;
        let extrinsic = Extrinsic::from_info(info).map_err(|e| invalid("camera", e.to_string()))?;
        let (w, h) = (info.width as usize, info.height as usize);
        // Unit bearings at pixel centres and at the half-pixel points around them. The point
        // `u + 0.5` of pixel `x` is the point `u - 0.5` of pixel `x + 1` (exact in f64), and
        // likewise in `v`, so each half-pixel point is unprojected once (three unprojections
        // per pixel instead of five, the same values); rows in parallel.
        let un = |u: f64, v: f64| model.unproject(&Vector2::new(u, v)).map(|b| b.normalize());
        use rayon::prelude::*;
        // `half_v[k][x]`: pixel column `x` at `v = k - 0.5`, k in 0..=h.
        let half_v: Vec<Vec<Option<Vector3<f64>>>> = (0..=h)
            .into_par_iter()
            .map(|k| (0..w).map(|x| un(x as f64, k as f64 - 0.5)).collect())
            .collect();
        let mut bearings = vec![[0f32; 3]; w * h];
        let mut pixel_angle = vec![0f32; w * h];
        bearings
            .par_chunks_mut(w)
            .zip(pixel_angle.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (brow, arow))| {
                let v = y as f64;
                // `half_u[k]`: `u = k - 0.5` on this row, k in 0..=w.
                let half_u: Vec<Option<Vector3<f64>>> =
                    (0..=w).map(|k| un(k as f64 - 0.5, v)).collect();
                let diff = |a: &Option<Vector3<f64>>, c: &Option<Vector3<f64>>| match (a, c) {
                    (Some(a), Some(c)) => (a - c).norm(),
                    _ => 0.0,
                };
                for x in 0..w {
                    if let Some(b) = un(x as f64, v) {
                        brow[x] = [b.x as f32, b.y as f32, b.z as f32];
                        let du = diff(&half_u[x + 1], &half_u[x]);
                        let dv = diff(&half_v[y + 1][x], &half_v[y][x]);
                        arow[x] = (du * dv).sqrt() as f32;
                    }
                }
            });
        if bearings.iter().all(|b| b[2] == 0.0) {
            return Err(invalid("camera", "no pixel can be unprojected"));
        }
        let mut probes = Vec::new();
        for j in 0..5 {
            for i in 0..7 {
                probes.push(Vector2::new(
                    (w as f64 - 1.0) * i as f64 / 6.0,
                    (h as f64 - 1.0) * j as f64 / 4.0,
                ));
            }
        }
        let probe_bc = probes.iter().map(|q| model.unproject(q)).collect();
        Ok(CameraGeometry {
            info: info.clone(),
            model,
            extrinsic,
            bearings,
            pixel_angle,
            probes,
            probe_bc,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.info.width as usize
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.info.height as usize
    }

    /// Camera rotation `R_WC` and centre `p_CinW` of a body pose.
    #[allow(non_snake_case)]
    pub fn camera_pose(&self, pose: &BodyPose) -> (Matrix3<f64>, Vector3<f64>) {
        let r_wb = pose.q_WB.to_rotation_matrix().into_inner();
        (
            r_wb * self.extrinsic.R_BC,
            pose.p_BinW + r_wb * self.extrinsic.p_CinB,
        )
    }

    /// The inner-loop form of a body pose, the camera centre wrapped into `period`.
    pub fn ray_pose(&self, pose: &BodyPose, period: (f64, f64)) -> RayPose {
        let (r, p) = self.camera_pose(pose);
        let mut rr = [0f32; 9];
        for i in 0..3 {
            for j in 0..3 {
                rr[3 * i + j] = r[(i, j)] as f32;
            }
        }
        RayPose {
            r: rr,
            p: [
                p.x.rem_euclid(period.0) as f32,
                p.y.rem_euclid(period.1) as f32,
                p.z as f32,
            ],
        }
    }

    /// Largest image displacement (px) of ground points seen by the probe pixels between two
    /// body poses. Points that leave the image count with their bearing change times the focal
    /// length scale (so the estimate never under-reports a fast rotation).
    pub fn probe_motion(&self, a: &BodyPose, b: &BodyPose) -> f64 {
        let (ra, pa) = self.camera_pose(a);
        let (rb, pb) = self.camera_pose(b);
        let mut max: f64 = 0.0;
        for (px, bc) in self.probes.iter().zip(&self.probe_bc) {
            let Some(bc) = *bc else {
                continue;
            };
            let d = ra * bc;
            if d.z >= -1e-6 || pa.z <= 0.0 {
                continue;
            }
            let x = pa + d * (-pa.z / d.z);
            let pc = rb.transpose() * (x - pb);
            let disp = match self.model.project(&pc) {
                Some(q) => (q - px).norm(),
                None => {
                    let f = self.focal_scale();
                    f * bc.angle(&pc)
                }
            };
            max = max.max(disp);
        }
        max
    }

    /// Image displacement (px) between body poses `a` and `b` of the ground points seen at the
    /// image points `px` (with their camera-axes bearings `bc`, `None` if they cannot be
    /// unprojected), added to `acc`. The same measure as [`CameraGeometry::probe_motion`], per point.
    pub fn points_motion(
        &self,
        px: &[Vector2<f64>],
        bc: &[Option<Vector3<f64>>],
        a: &BodyPose,
        b: &BodyPose,
        acc: &mut [f64],
    ) {
        let (ra, pa) = self.camera_pose(a);
        let (rb, pb) = self.camera_pose(b);
        let rbt = rb.transpose();
        let f = self.focal_scale();
        for ((q, bc), acc) in px.iter().zip(bc).zip(acc.iter_mut()) {
            let Some(bc) = bc else { continue };
            let d = ra * bc;
            if d.z >= -1e-6 || pa.z <= 0.0 {
                continue;
            }
            let x = pa + d * (-pa.z / d.z);
            let pc = rbt * (x - pb);
            *acc += match self.model.project(&pc) {
                Some(p) => (p - q).norm(),
                None => f * bc.angle(&pc),
            };
        }
    }

    /// A focal length scale (px per rad) of the model near the centre.
    pub fn focal_scale(&self) -> f64 {
        let c = Vector2::new(self.width() as f64 / 2.0, self.height() as f64 / 2.0);
        let i = self.pixel_angle[(c.y as usize) * self.width() + c.x as usize] as f64;
        if i > 0.0 { 1.0 / i } else { 200.0 }
    }

    /// Per-pixel texture level of detail at a pose (see the module docs).
    pub fn lod_map(&self, pose: &RayPose, texture: &Texture, out: &mut Vec<f32>) {
        use rayon::prelude::*;
        let sky = (texture.num_levels() - 1) as f32;
        out.resize(self.bearings.len(), 0.0);
        let w = self.width();
        out.par_chunks_mut(w)
            .zip(
                self.bearings
                    .par_chunks(w)
                    .zip(self.pixel_angle.par_chunks(w)),
            )
            .for_each(|(o, (bs, al))| {
                for ((o, b), a) in o.iter_mut().zip(bs).zip(al) {
                    *o = match ground_hit(b, pose) {
                        Some((_, _, t, cos)) => texture.lod(t * a / cos.sqrt()),
                        None => sky,
                    };
                }
            });
    }
}

/// A tiling of the image into `tile_px` squares, with the tile corners (pixel edges) as motion
/// probes: the cameras give each tile the temporal samples its own image motion needs.
#[derive(Debug, Clone)]
pub struct TileGrid {
    pub tile_px: usize,
    /// Tiles across and down.
    pub ntx: usize,
    pub nty: usize,
    corner_px: Vec<Vector2<f64>>,
    corner_bc: Vec<Option<Vector3<f64>>>,
}

impl TileGrid {
    /// The tiling of `geom`'s image.
    pub fn new(geom: &CameraGeometry, tile_px: usize) -> Self {
        let (w, h) = (geom.width(), geom.height());
        let ts = tile_px.max(1);
        let (ntx, nty) = (w.div_ceil(ts), h.div_ceil(ts));
        let mut corner_px = Vec::with_capacity((ntx + 1) * (nty + 1));
        for j in 0..=nty {
            for i in 0..=ntx {
                corner_px.push(Vector2::new(
                    (i * ts).min(w) as f64 - 0.5,
                    (j * ts).min(h) as f64 - 0.5,
                ));
            }
        }
        let corner_bc = corner_px
            .iter()
            .map(|q| geom.model.unproject(q).map(|b| b.normalize()))
            .collect();
        TileGrid {
            tile_px: ts,
            ntx,
            nty,
            corner_px,
            corner_bc,
        }
    }

    /// Pixel rectangle `(x0, y0, w, h)` of tile `(i, j)`.
    pub fn rect(&self, geom: &CameraGeometry, i: usize, j: usize) -> (usize, usize, usize, usize) {
        let (x0, y0) = (i * self.tile_px, j * self.tile_px);
        (
            x0,
            y0,
            self.tile_px.min(geom.width() - x0),
            self.tile_px.min(geom.height() - y0),
        )
    }

    /// Number of tiles.
    pub fn len(&self) -> usize {
        self.ntx * self.nty
    }

    /// True if there are no tiles (never, for a valid camera).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A zeroed corner-motion accumulator for [`TileGrid::accumulate_motion`].
    pub fn corner_acc(&self) -> Vec<f64> {
        vec![0.0; self.corner_px.len()]
    }

    /// Add the image motion (px) of every tile corner between body poses `a` and `b` to `acc`
    /// (one step of a trajectory; [`CameraGeometry::points_motion`] at the corners).
    pub fn accumulate_motion(
        &self,
        geom: &CameraGeometry,
        a: &BodyPose,
        b: &BodyPose,
        acc: &mut [f64],
    ) {
        geom.points_motion(&self.corner_px, &self.corner_bc, a, b, acc);
    }

    /// Largest accumulated motion of each tile's four corners (tiles row-major).
    pub fn tile_max(&self, acc: &[f64]) -> Vec<f64> {
        let row = self.ntx + 1;
        let mut out = Vec::with_capacity(self.len());
        for j in 0..self.nty {
            for i in 0..self.ntx {
                let c = j * row + i;
                out.push(
                    acc[c]
                        .max(acc[c + 1])
                        .max(acc[c + row])
                        .max(acc[c + row + 1]),
                );
            }
        }
        out
    }

    /// Largest corner motion (px) of every tile (row-major) over `[t0, t1]`, summed over the
    /// recorded poses inside the interval.
    pub fn tile_motion(
        &self,
        geom: &CameraGeometry,
        history: &PoseHistory,
        t0: Nanos,
        t1: Nanos,
    ) -> Vec<f64> {
        let mut acc = self.corner_acc();
        if let Some(mut prev) = history.at(t0) {
            for t in history.times_between(t0, t1).chain(std::iter::once(t1)) {
                let p = history.at(t).unwrap_or(prev);
                self.accumulate_motion(geom, &prev, &p, &mut acc);
                prev = p;
            }
        }
        self.tile_max(&acc)
    }
}

/// How a camera chooses its temporal samples (see the cameras' module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Each tile gets the samples its own image motion needs.
    #[default]
    Adaptive,
    /// Every pixel gets the samples the fastest probe needs (the reference schedule).
    Uniform,
}

/// Ray / ground intersection of bearing `b` at `pose`: `(x, y, t, cos_incidence)`.
#[inline(always)]
pub fn ground_hit(b: &[f32; 3], pose: &RayPose) -> Option<(f32, f32, f32, f32)> {
    let r = &pose.r;
    let dz = r[6] * b[0] + r[7] * b[1] + r[8] * b[2];
    if dz >= -1e-4 || pose.p[2] <= 0.0 {
        return None;
    }
    let dx = r[0] * b[0] + r[1] * b[1] + r[2] * b[2];
    let dy = r[3] * b[0] + r[4] * b[1] + r[5] * b[2];
    let t = -pose.p[2] / dz;
    Some((pose.p[0] + t * dx, pose.p[1] + t * dy, t, -dz))
}

/// Reflectance seen by a pixel (bearing `b`, level of detail `lod`) at `pose`.
#[inline(always)]
pub fn reflectance(b: &[f32; 3], lod: f32, pose: &RayPose, texture: &Texture) -> f32 {
    match ground_hit(b, pose) {
        Some((x, y, _, _)) => texture.sample_lod(x, y, lod),
        None => texture.mean() as f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::camera::reference_frame_camera;

    #[test]
    fn bearing_table_is_the_pointwise_unprojection() {
        // The shared half-pixel points give the bits of five unprojections per pixel.
        for info in [
            reference_frame_camera(),
            ftq_core::camera::reference_event_camera(),
        ] {
            let g = CameraGeometry::new(&info).unwrap();
            let un = |u: f64, v: f64| g.model.unproject(&Vector2::new(u, v));
            let w = g.width();
            for k in (0..g.bearings.len()).step_by(7) {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                let Some(b) = un(u, v) else {
                    assert_eq!(g.bearings[k], [0.0; 3]);
                    continue;
                };
                let b = b.normalize();
                assert_eq!(g.bearings[k], [b.x as f32, b.y as f32, b.z as f32]);
                let d = |a: Option<Vector3<f64>>, c: Option<Vector3<f64>>| match (a, c) {
                    (Some(a), Some(c)) => (a.normalize() - c.normalize()).norm(),
                    _ => 0.0,
                };
                let du = d(un(u + 0.5, v), un(u - 0.5, v));
                let dv = d(un(u, v + 0.5), un(u, v - 0.5));
                assert_eq!(
                    g.pixel_angle[k].to_bits(),
                    ((du * dv).sqrt() as f32).to_bits()
                );
            }
        }
    }

    #[test]
    fn bearing_table_hits_the_ground_below() {
        let g = CameraGeometry::new(&reference_frame_camera()).unwrap();
        let pose = BodyPose {
            t_ns: 0,
            p_BinW: Vector3::new(0.0, 0.0, 2.0),
            q_WB: UnitQuaternion::identity(),
        };
        let rp = g.ray_pose(&pose, (100.0, 100.0));
        let c = 124 * g.width() + 192;
        let (_, _, t, cos) = ground_hit(&g.bearings[c], &rp).unwrap();
        assert!((t - (2.0 - 0.0515)).abs() < 0.01, "{t}");
        assert!(cos > 0.99);
        // Pixel angle ~ 1/f at the centre.
        assert!((g.pixel_angle[c] * 241.3 - 1.0).abs() < 0.02);
    }

    #[test]
    fn probe_motion_of_a_yaw_rotation() {
        let g = CameraGeometry::new(&reference_frame_camera()).unwrap();
        let a = BodyPose {
            t_ns: 0,
            p_BinW: Vector3::new(0.0, 0.0, 2.0),
            q_WB: UnitQuaternion::identity(),
        };
        let b = BodyPose {
            q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.01),
            ..a
        };
        // Farthest probe (a corner) is ~ 225 px from the centre in the distorted image.
        let m = g.probe_motion(&a, &b);
        assert!(m > 1.0 && m < 3.0, "{m}");
    }

    #[test]
    fn history_interpolates() {
        let mut h = PoseHistory::new(1_000_000_000);
        for k in 0..3 {
            h.push(BodyPose {
                t_ns: k * 10,
                p_BinW: Vector3::new(k as f64, 0.0, 0.0),
                q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, k as f64 * 0.1),
            });
        }
        let p = h.at(15).unwrap();
        assert!((p.p_BinW.x - 1.5).abs() < 1e-12);
        assert!((p.q_WB.euler_angles().2 - 0.15).abs() < 1e-12);
    }
}
