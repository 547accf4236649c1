//! Optional rerun logging (cargo feature `rerun`, off by default): trajectories, camera and
//! event frames with tracked features, landmarks, to a live viewer or an `.rrd` file.
//!
//! Entity paths: `world/<name>/trajectory` (line strip), `world/<name>/pose` (transform),
//! `world/landmarks` (points), `camera/image` (mono8), `camera/features` (2-D points),
//! `events/frame` (event frame: ON events white, OFF black on grey). Time line `t` in seconds.
//! The MCAP logs remain the record; the rerun viewer opens those too.

use crate::traj_files::Trajectory;
use ftq_core::msg::{EventPacket, Image};
use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;

/// A rerun logging problem.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    #[error("rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    #[error("invalid rerun application id `{0}` (must not be empty)")]
    AppId(String),
}

fn app_id(app: &str) -> Result<rerun::ApplicationId, RerunError> {
    rerun::ApplicationId::try_new(app).map_err(|_| RerunError::AppId(app.to_string()))
}

/// A rerun recording.
pub struct RerunLogger {
    rec: rerun::RecordingStream,
}

fn v3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl RerunLogger {
    /// Record to an `.rrd` file.
    pub fn save(app: &str, path: impl AsRef<Path>) -> Result<Self, RerunError> {
        Ok(Self {
            rec: rerun::RecordingStreamBuilder::new(app_id(app)?).save(path.as_ref())?,
        })
    }

    /// Stream to a viewer started (or found) on this machine.
    pub fn spawn(app: &str) -> Result<Self, RerunError> {
        Ok(Self {
            rec: rerun::RecordingStreamBuilder::new(app_id(app)?).spawn()?,
        })
    }

    fn log<AS: ?Sized + rerun::AsComponents>(
        &self,
        path: impl Into<rerun::EntityPath>,
        what: &AS,
    ) -> Result<(), RerunError> {
        Ok(self.rec.log(path, what)?)
    }

    /// Set the time (s) of the following logs.
    pub fn set_time(&self, t_s: f64) {
        self.rec.set_duration_secs("t", t_s);
    }

    /// A whole trajectory as a line strip under `world/<name>`.
    pub fn log_trajectory(&self, name: &str, t: &Trajectory) -> Result<(), RerunError> {
        let pts: Vec<[f32; 3]> = t.p.iter().map(v3).collect();
        self.log(
            format!("world/{name}/trajectory"),
            &rerun::LineStrips3D::new([pts]),
        )
    }

    /// The current pose of `name`.
    #[allow(non_snake_case)]
    pub fn log_pose(
        &self,
        name: &str,
        p_BinW: &Vector3<f64>,
        q_WB: &UnitQuaternion<f64>,
    ) -> Result<(), RerunError> {
        let q = rerun::Quaternion::from_xyzw([
            q_WB.i as f32,
            q_WB.j as f32,
            q_WB.k as f32,
            q_WB.w as f32,
        ]);
        self.log(
            format!("world/{name}/pose"),
            &rerun::Transform3D::from_translation_rotation(v3(p_BinW), q),
        )
    }

    /// A frame-camera image.
    pub fn log_image(&self, im: &Image) -> Result<(), RerunError> {
        self.log(
            "camera/image",
            &rerun::Image::from_elements(&im.data, [im.width, im.height], rerun::ColorModel::L),
        )
    }

    /// Tracked features (pixel coordinates) on the camera image.
    pub fn log_features(&self, pts: &[(f64, f64)]) -> Result<(), RerunError> {
        let p: Vec<[f32; 2]> = pts.iter().map(|&(x, y)| [x as f32, y as f32]).collect();
        self.log("camera/features", &rerun::Points2D::new(p))
    }

    /// An event frame accumulated from a packet (grey 128, ON 255, OFF 0; last event wins).
    pub fn log_event_frame(&self, p: &EventPacket) -> Result<(), RerunError> {
        let mut img = vec![128u8; (p.width * p.height) as usize];
        for e in &p.events {
            if (e.x as u32) < p.width && (e.y as u32) < p.height {
                img[e.y as usize * p.width as usize + e.x as usize] =
                    if e.polarity { 255 } else { 0 };
            }
        }
        self.log(
            "events/frame",
            &rerun::Image::from_elements(&img, [p.width, p.height], rerun::ColorModel::L),
        )
    }

    /// Landmarks in the world.
    pub fn log_landmarks(&self, pts: &[Vector3<f64>]) -> Result<(), RerunError> {
        let p: Vec<[f32; 3]> = pts.iter().map(v3).collect();
        self.log("world/landmarks", &rerun::Points3D::new(p))
    }
}
