//! Timing of the simulator in the relaxed-hover spin after a rotor-2 failure (the benchmark's
//! scenario), with per-packet sampling statistics. Args: camera ("events", "frames" or "none"),
//! span (ms),
//! sampling ("adaptive" or "uniform"), "hover" to hover without a failure instead ("spin" keeps
//! the failure), the event camera's `max_px_per_sample` (default 1), "linear" to read the
//! reflectance and take its `ln` per sample instead of the log-domain texture. Prints wall and CPU time
//! (the machine may be shared), and the wall and CPU time of `Simulator::new` (texture, camera
//! tables).
use ftq_core::msg::SensorMsg;
use ftq_sim::dynamics::{paper_primary_axis, relaxed_hover};
use ftq_sim::world::TextureSpec;
use ftq_sim::{CameraChoice, RigidBodyState, Scenario, Simulator};
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let camera = match args.first().map(|s| s.as_str()) {
        Some("frames") => CameraChoice::Frames,
        Some("none") => CameraChoice::None,
        _ => CameraChoice::Events,
    };
    let ms: i64 = args.get(1).map(|s| s.parse().expect("ms")).unwrap_or(100);
    let mut sc = Scenario {
        seed: 1,
        duration_s: 1.0,
        ground: TextureSpec::default(),
        ..Default::default()
    };
    sc.start.hovering = true;
    sc.start.position = [0.0, 0.0, 2.0];
    sc.sensors.camera = camera;
    if args.get(2).map(|s| s.as_str()) == Some("uniform") {
        sc.sensors.event_camera.sampling = ftq_sim::event_camera::Sampling::Uniform;
        sc.sensors.event_camera.max_px_per_sample = 0.5;
        sc.sensors.frame_camera.sampling = ftq_sim::event_camera::Sampling::Uniform;
    }
    if let Some(px) = args.get(4) {
        sc.sensors.event_camera.max_px_per_sample = px.parse().expect("max px per sample");
    }
    if args.get(5).map(|s| s.as_str()) == Some("linear") {
        sc.sensors.event_camera.log_texture = false;
    }
    let n = paper_primary_axis(&sc.dynamics.vehicle, 2, 0.15);
    let eq = relaxed_hover(&sc.dynamics, 2, n).expect("relaxed hover");
    let (setup_wall, setup_cpu) = (std::time::Instant::now(), cpu_s());
    let mut sim = Simulator::new(&sc).expect("simulator");
    println!(
        "Simulator::new: wall {:.3} s, CPU {:.2} s",
        setup_wall.elapsed().as_secs_f64(),
        cpu_s() - setup_cpu
    );
    let hover = args.get(3).map(|s| s.as_str()) == Some("hover");
    let u = if hover {
        [sc.dynamics.vehicle.hover_thrust_per_rotor(); 4]
    } else {
        eq.thrust
    };
    if !hover {
        sim.fail_rotor_now(2).expect("rotor");
    }
    let q = UnitQuaternion::rotation_between(&eq.n_B, &Vector3::z())
        .unwrap_or_else(UnitQuaternion::identity);
    if !hover {
        sim.set_initial_state(RigidBodyState {
            p_BinW: Vector3::new(0.0, 0.0, 2.0),
            v_BinW: Vector3::zeros(),
            q_WB: q,
            omega_B: eq.omega_B,
            thrust: eq.thrust,
        })
        .expect("state");
    }
    let wall = std::time::Instant::now();
    let cpu0 = cpu_s();
    let mut blur_mean = 0.0;
    let (mut events, mut samples, mut mean, mut packets, mut blur) = (0, 0, 0.0, 0, 0);
    let mut t = 0;
    while t < ms * 1_000_000 {
        t += 5_000_000;
        for m in sim.step(&u, t).expect("step") {
            match m {
                SensorMsg::Events(p) => {
                    events += p.events.len();
                    let s = sim.event_camera().expect("events").last_stats();
                    samples += s.samples;
                    mean += s.mean_samples;
                    packets += 1;
                }
                SensorMsg::Image(_) => {
                    if let Some(s) = sim.frame_camera().and_then(|c| c.last_stats()) {
                        blur += s.blur_samples;
                        blur_mean += s.mean_samples;
                    }
                }
                _ => {}
            }
        }
    }
    let el = wall.elapsed().as_secs_f64();
    let cpu = cpu_s() - cpu0;
    println!(
        "{ms} ms simulated in {el:.3} s ({:.3}x real time); {events} events, {packets} packets, probe samples/packet {:.1}, mean per pixel {:.1}; blur samples {blur} (mean per pixel {blur_mean:.0}); CPU {cpu:.3} s",
        ms as f64 * 1e-3 / el,
        samples as f64 / packets.max(1) as f64,
        mean / packets.max(1) as f64
    );
}

fn cpu_s() -> f64 {
    ftq_core::time::process_cpu_s()
}
