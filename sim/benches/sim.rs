//! Simulator speed on this machine. Each benchmark simulates a fixed span of simulated time, so
//! the real-time factor is `simulated span / measured time`:
//!
//! - `frames_hover_1s`: plant + IMU + range + frame camera (auto-exposure, blur, noise), 1 s of
//!   hover at 2 m, 500 lux: target >= 10x real time (< 100 ms);
//! - `frames_spin_1s`: the same in the relaxed-hover spin after a failure (~22 rad/s), where the
//!   motion blur needs up to ~11 temporal samples per pixel (2 ms auto-exposure at 500 lux,
//!   ~6 on average over the image's tiles);
//! - `frames_spin_1s_trilinear_baseline`: the same with `blur_trilinear = true` (two mip levels
//!   blended in blurred tiles too, the renderer before session 5 round 2), the baseline of the
//!   nearest-level reads in the same run;
//! - `events_spin_100ms`: plant + IMU + range + event camera in the relaxed-hover spin,
//!   100 ms (throughput reported in events per second of wall time), default (adaptive)
//!   sampling; target >= 1x real time (< 100 ms);
//! - `events_spin_100ms_2px`: the same at `max_px_per_sample = 2` (half the samples);
//! - `events_spin_100ms_ln_reads_baseline`: the default with `log_texture = false` (the `ln` of
//!   every reflectance read, the input before the log-domain texture);
//! - `events_spin_100ms_uniform_baseline`: the same with the previous default schedule (uniform,
//!   0.5 px per sample), the baseline of the speed-up in the same run.
//!
//! - `texture_build_2048`, `simulator_new_cached_texture`: start-up, the default texture built
//!   from scratch and a further `Simulator::new` with the same ground (texture from the cache).
//!
//! Run: `cargo bench -p ftq-sim --bench sim`.

use divan::Bencher;
use divan::counter::ItemsCount;
use ftq_core::msg::SensorMsg;
use ftq_sim::dynamics::{paper_primary_axis, relaxed_hover};
use ftq_sim::event_camera::{EventCameraParams, Sampling};
use ftq_sim::world::TextureSpec;
use ftq_sim::{CameraChoice, RigidBodyState, Scenario, Simulator};
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    divan::main();
}

fn scenario(camera: CameraChoice) -> Scenario {
    scenario_with(camera, EventCameraParams::default())
}

fn scenario_with(camera: CameraChoice, events: EventCameraParams) -> Scenario {
    let mut s = Scenario {
        seed: 1,
        duration_s: 1.0,
        ground: TextureSpec::default(),
        ..Default::default()
    };
    s.start.hovering = true;
    s.start.position = [0.0, 0.0, 2.0];
    s.sensors.camera = camera;
    s.sensors.event_camera = events;
    s
}

/// A simulator in the relaxed hover of a rotor-2 failure, and the equilibrium thrusts.
fn spinning(camera: CameraChoice) -> (Simulator, [f64; 4]) {
    spinning_with(camera, EventCameraParams::default())
}

fn spinning_with(camera: CameraChoice, events: EventCameraParams) -> (Simulator, [f64; 4]) {
    spinning_scenario(&scenario_with(camera, events))
}

fn spinning_scenario(sc: &Scenario) -> (Simulator, [f64; 4]) {
    let n = paper_primary_axis(&sc.dynamics.vehicle, 2, 0.15);
    let eq = relaxed_hover(&sc.dynamics, 2, n).expect("relaxed hover");
    let mut sim = Simulator::new(sc).expect("simulator");
    sim.fail_rotor_now(2).expect("rotor");
    // Attitude with the primary axis vertical.
    let q = UnitQuaternion::rotation_between(&eq.n_B, &Vector3::z())
        .unwrap_or_else(UnitQuaternion::identity);
    sim.set_initial_state(RigidBodyState {
        p_BinW: Vector3::new(0.0, 0.0, 2.0),
        v_BinW: Vector3::zeros(),
        q_WB: q,
        omega_B: eq.omega_B,
        thrust: eq.thrust,
    })
    .expect("state");
    (sim, eq.thrust)
}

fn fly(sim: &mut Simulator, u: [f64; 4], span_ns: i64) -> usize {
    let mut events = 0;
    let mut t = 0;
    while t < span_ns {
        t += 5_000_000;
        for m in sim.step(&u, t).expect("step") {
            if let SensorMsg::Events(p) = m {
                events += p.events.len();
            }
        }
    }
    events
}

/// Start-up: the default procedural ground texture built from scratch (no cache), the cost the
/// first `Simulator::new` of a process pays.
#[divan::bench(sample_count = 3)]
fn texture_build_2048(b: Bencher) {
    b.bench_local(|| ftq_sim::world::Texture::procedural(1, 2048, 0.005, 0.16).expect("texture"));
}

/// Start-up of a further simulator with the same ground in the same process (texture from the
/// cache; the camera tables are built again).
#[divan::bench(sample_count = 3)]
fn simulator_new_cached_texture(b: Bencher) {
    let sc = scenario(CameraChoice::Frames);
    Simulator::new(&sc).expect("warm the cache");
    b.bench_local(|| Simulator::new(&sc).expect("sim"));
}

#[divan::bench(sample_count = 5)]
fn frames_hover_1s(b: Bencher) {
    b.with_inputs(|| Simulator::new(&scenario(CameraChoice::Frames)).expect("sim"))
        .bench_local_values(|mut sim| {
            let u = [sim.scenario().dynamics.vehicle.hover_thrust_per_rotor(); 4];
            fly(&mut sim, u, 1_000_000_000)
        });
}

#[divan::bench(sample_count = 3)]
fn frames_spin_1s(b: Bencher) {
    b.with_inputs(|| spinning(CameraChoice::Frames))
        .bench_local_values(|(mut sim, u)| fly(&mut sim, u, 1_000_000_000));
}

#[divan::bench(sample_count = 2)]
fn frames_spin_1s_uniform_baseline(b: Bencher) {
    let mut sc = scenario(CameraChoice::Frames);
    sc.sensors.frame_camera.sampling = Sampling::Uniform;
    b.with_inputs(|| spinning_scenario(&sc))
        .bench_local_values(|(mut sim, u)| fly(&mut sim, u, 1_000_000_000));
}

#[divan::bench(sample_count = 3)]
fn frames_spin_1s_trilinear_baseline(b: Bencher) {
    let mut sc = scenario(CameraChoice::Frames);
    sc.sensors.frame_camera.blur_trilinear = true;
    b.with_inputs(|| spinning_scenario(&sc))
        .bench_local_values(|(mut sim, u)| fly(&mut sim, u, 1_000_000_000));
}

/// 100 ms of the 22 rad/s spin with the event camera set to `p`; the events are counted once
/// first, so the throughput counter is exact for this seed.
fn events_spin(b: Bencher, p: EventCameraParams) {
    let (mut probe, u) = spinning_with(CameraChoice::Events, p.clone());
    let n = fly(&mut probe, u, 100_000_000);
    b.counter(ItemsCount::new(n))
        .with_inputs(|| spinning_with(CameraChoice::Events, p.clone()))
        .bench_local_values(|(mut sim, u)| fly(&mut sim, u, 100_000_000));
}

#[divan::bench(sample_count = 2)]
fn events_spin_100ms(b: Bencher) {
    events_spin(b, EventCameraParams::default());
}

#[divan::bench(sample_count = 2)]
fn events_spin_100ms_2px(b: Bencher) {
    // The same at 2 px of motion per sample (a configuration for sweeps: +1.9 % events).
    let p = EventCameraParams {
        max_px_per_sample: 2.0,
        ..Default::default()
    };
    events_spin(b, p);
}

#[divan::bench(sample_count = 2)]
fn events_spin_100ms_ln_reads_baseline(b: Bencher) {
    // The default schedule with the `ln` of every reflectance read instead of the log-domain
    // texture (the input before session 5), the baseline of that step in the same run.
    let p = EventCameraParams {
        log_texture: false,
        ..Default::default()
    };
    events_spin(b, p);
}

#[divan::bench(sample_count = 1)]
fn events_spin_100ms_uniform_baseline(b: Bencher) {
    let old = EventCameraParams {
        sampling: Sampling::Uniform,
        max_px_per_sample: 0.5,
        ..Default::default()
    };
    events_spin(b, old);
}
