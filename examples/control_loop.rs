//! A fixed-rate control loop, as a user embedding the policy would write it:
//! generate a cubby problem, then step the policy at a target rate from the
//! start configuration, feeding each next q back, and report the achieved rate
//! and step-time jitter.
//!
//!     cargo run --release --example control_loop -- [--hz 30] [--steps 60] [--paper]
//!
//! The policy is the shipped default model (which does not reach targets
//! yet: this measures the loop, not the policy's skill); `--paper` runs
//! seeded random weights of the paper's size instead, for its step rate.
//! examples/python/control_loop.py is the same loop from Python.

use std::time::{Duration, Instant};

use avoid_everything::gpu::Gpu;
use avoid_everything::model::any::{ModelWeights, NetWeights};
use avoid_everything::model::config::MpiFormerConfig;
use avoid_everything::model::net::PolicyNet;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::policy::{Observation, Policy};
use avoid_everything::robot::Robot;
use avoid_everything::scene::env::{generate, EnvKind, EnvOptions};

fn arg<T: std::str::FromStr>(name: &str, default: T) -> T {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    let hz: f64 = arg("--hz", 30.0);
    let steps: usize = arg("--steps", 60);
    let paper = std::env::args().any(|a| a == "--paper");
    let gpu = Gpu::from_env()?;
    let robot = Robot::panda()?;
    let mut rng = avoid_everything::testing::rng(1);
    let weights = if paper {
        ModelWeights::MpiFormer(MpiFormerWeights::random(
            MpiFormerConfig::default(),
            &mut rng,
        )?)
    } else {
        ModelWeights::from_safetensors(avoid_everything::demo::DEFAULT_WEIGHTS, None)?
    };
    let model_robot = avoid_everything::observe::robot_for(&robot, weights.robot_points())?;
    let problem = generate(
        &robot,
        EnvKind::Cubby,
        1,
        0,
        &EnvOptions {
            ik_retries: 200,
            ..EnvOptions::default()
        },
    )?;
    let obstacles = problem
        .obstacles
        .surface_points(weights.obstacle_points(), &mut rng)?;
    let mut policy = Policy::new(&gpu, &weights, &model_robot, 1)?;
    println!(
        "adapter: {}; {}; {steps} steps at {hz} Hz",
        gpu.adapter_info().name,
        policy.net.describe()
    );

    let period = Duration::from_secs_f64(1.0 / hz);
    let mut q = problem.start.clone();
    let mut step_times = Vec::with_capacity(steps);
    let start = Instant::now();
    let mut next_tick = start;
    for _ in 0..steps {
        let t = Instant::now();
        let out = policy.step(
            &gpu,
            &[Observation {
                q: &q,
                target: problem.target.matrix(),
                obstacle_points: &obstacles,
            }],
        )?;
        q = out[0].next_q.clone();
        step_times.push(t.elapsed());
        next_tick += period;
        if let Some(wait) = next_tick.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let total = start.elapsed().as_secs_f64();
    step_times.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let mean = step_times.iter().map(|d| ms(*d)).sum::<f64>() / steps as f64;
    let (p50, p99, max) = (
        ms(step_times[steps / 2]),
        ms(step_times[(steps * 99 / 100).min(steps - 1)]),
        ms(step_times[steps - 1]),
    );
    println!("achieved {:.1} Hz (target {hz}); step time mean {mean:.2} ms, p50 {p50:.2}, p99 {p99:.2}, max {max:.2} ms", steps as f64 / total);
    let err = (robot.target_pose(&q)?.w_axis.truncate()
        - problem.target.matrix().w_axis.truncate())
    .length();
    println!("final distance to target {err:.3} m");
    Ok(())
}
