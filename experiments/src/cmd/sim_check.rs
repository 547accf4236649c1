//! `ftq sim-check`: the simulator's fidelity report (Markdown): relaxed-hover spin after a
//! failure, motion-blur length, event-count convergence in the sampling rate, and the frame /
//! event statistics at the paper's illuminances. Every number is computed here, by
//! `ftq_sim::fidelity`.

use anyhow::{Context, Result};
use clap::Args;
use ftq_sim::dynamics::DynamicsParams;
use ftq_sim::fidelity;

#[derive(Debug, Args)]
pub struct SimCheckArgs {
    /// Yaw rate of the event-rate and sampling checks (rad/s).
    #[arg(long, default_value_t = 20.0)]
    pub spin: f64,
    /// Duration of each spinning event run (ms, multiple of 5).
    #[arg(long, default_value_t = 50)]
    pub spin_ms: i64,
    /// Duration of each static noise run (ms, multiple of 5).
    #[arg(long, default_value_t = 500)]
    pub noise_ms: i64,
    /// Scene illuminances of the table (lux).
    #[arg(long, value_delimiter = ',', default_value = "500,100,50,10,1")]
    pub lux: Vec<f64>,
}

pub fn run(a: SimCheckArgs) -> Result<()> {
    if !(a.spin.is_finite() && a.spin_ms >= 5 && a.noise_ms >= 5) {
        anyhow::bail!("--spin must be finite and --spin-ms / --noise-ms at least 5");
    }
    println!("# ftq-sim fidelity report\n");
    let p = DynamicsParams::default();
    println!("## Spin after a rotor failure (relaxed hover, primary axis tilt 0.15)\n");
    println!("| failed rotor | spin rate (rad/s) | thrusts (N) |\n| --- | --- | --- |");
    for (f, eq) in fidelity::spin_check(&p)
        .context("relaxed hover")?
        .iter()
        .enumerate()
    {
        println!(
            "| {f} | {:.2} | {:.2}, {:.2}, {:.2}, {:.2} |",
            eq.spin_rate, eq.thrust[0], eq.thrust[1], eq.thrust[2], eq.thrust[3]
        );
    }
    println!(
        "\nPaper: > 20 rad/s; target 20-25 rad/s (yaw damping {:.2e} N m s/rad).\n",
        p.yaw_damping
    );

    println!("## Motion blur (bright dot at 0.5 m from the yaw axis, hover at 2 m)\n");
    println!(
        "| omega (rad/s) | exposure (ms) | samples | measured (m) | omega r T (m) | error |\n| --- | --- | --- | --- | --- | --- |"
    );
    for (w, t) in [(20.0, 0.011), (20.0, 0.004), (10.0, 0.008), (5.0, 0.002)] {
        let b = fidelity::blur_check(w, t, 0.5).context("blur check")?;
        println!(
            "| {w} | {:.1} | {} | {:.4} | {:.4} | {:+.1} % |",
            t * 1e3,
            b.samples,
            b.measured_m,
            b.expected_m,
            100.0 * (b.measured_m / b.expected_m - 1.0)
        );
    }

    let tex = fidelity::default_texture().context("texture")?;
    let ms = (a.spin_ms / 5).max(1) * 5;
    println!(
        "\n## Event count vs sampling rate ({} rad/s yaw, {ms} ms, noise-free pixels)\n",
        a.spin
    );
    let (base, fine) =
        fidelity::event_sampling_check(&tex, a.spin, ms).context("event sampling")?;
    println!("| max motion per sample | samples | events |\n| --- | --- | --- |");
    for r in [&base, &fine] {
        println!(
            "| {} px | {} | {} |",
            r.max_px_per_sample, r.samples, r.events
        );
    }
    println!(
        "\nChange when the sampling rate doubles: {:.2} % (must be < 5 %).\n",
        100.0 * (base.events as f64 - fine.events as f64).abs() / fine.events.max(1) as f64
    );

    println!(
        "## Illuminance table (hover at 2 m; events under a {} rad/s yaw)\n",
        a.spin
    );
    println!("{}", fidelity::LuxRow::MARKDOWN_HEADER);
    let noise_ms = (a.noise_ms / 5).max(1) * 5;
    for &lux in &a.lux {
        let r = fidelity::lux_row(&tex, lux, a.spin, ms, noise_ms)
            .with_context(|| format!("lux {lux}"))?;
        println!("{}", r.markdown_row());
    }
    Ok(())
}
