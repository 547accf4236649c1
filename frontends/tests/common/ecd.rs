//! The Event Camera Dataset's `slider_depth` excerpt (../shared/data/ecd_slider_depth), shared by
//! the integration tests and the event-frame unit tests (included with `#[path]`): its first 50k
//! events and its DAVIS240C calibration.

use ftq_core::camera::AnyCamera;
use ftq_core::msg::{CameraModel, Event};

/// `events_chunk_first50k.txt`: one event per line, `t x y polarity` (t in seconds).
pub fn events() -> Vec<Event> {
    std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/ecd_slider_depth/events_chunk_first50k.txt"
    ))
    .expect("ecd_slider_depth events")
    .lines()
    .filter(|l| !l.trim().is_empty())
    .map(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        let t: f64 = f[0].parse().expect("event time");
        Event {
            t_ns: (t * 1e9).round() as i64,
            x: f[1].parse().expect("event x"),
            y: f[2].parse().expect("event y"),
            polarity: f[3] == "1",
        }
    })
    .collect()
}

/// The DAVIS240C of the dataset (`calib.txt`: fx fy cx cy k1 k2 p1 p2 k3, k3 = 0), 240 x 180.
pub fn davis240() -> AnyCamera {
    AnyCamera::from_model(
        240,
        180,
        &CameraModel::PinholeRadtan {
            fx: 335.419462958,
            fy: 335.352935612,
            cx: 129.924663379,
            cy: 99.1864303447,
            k1: -0.138592767408,
            k2: 0.0933736664192,
            p1: -0.000335586987532,
            p2: 0.000173720158228,
        },
    )
    .expect("DAVIS240 calibration")
}
