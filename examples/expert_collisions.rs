//! Whether the evaluation's collision check (CollisionRule::EVALUATION, the
//! sphere model of the metrics) flags the expert's own states: the fraction of
//! expert trajectories with a self or scene collision in any state.
//!
//!     cargo run --release --example expert_collisions -- DATA.hdf5 [--max 400]

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::robot::Robot;
use avoid_everything::scene::collision::{cpu, CollisionRule};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or_else(|| anyhow::anyhow!("usage: DATA.hdf5 [--max N]"))?;
    let max = match args.iter().position(|a| a == "--max") {
        Some(i) => args[i + 1].parse()?,
        None => 400usize,
    };
    let robot = Robot::panda()?;
    let set = ExpertSet::read(std::path::Path::new(path), &robot)?;
    let (mut selfs, mut scenes, mut self_states, mut states) = (0, 0, 0, 0);
    let n = set.trajectories.len().min(max);
    for (t, scene) in set.trajectories.iter().zip(&set.obstacles).take(n) {
        let (mut s, mut c) = (false, false);
        for q in t {
            let r = cpu::check(&robot, scene, q, CollisionRule::EVALUATION)?;
            s |= r.self_collision;
            c |= r.scene_collision;
            self_states += r.self_collision as usize;
            states += 1;
        }
        selfs += s as usize;
        scenes += c as usize;
    }
    println!(
        "{n} expert trajectories: self collision in {selfs} ({:.1} %), scene collision in {scenes} ({:.1} %); self-colliding states {self_states} of {states}",
        100.0 * selfs as f64 / n as f64,
        100.0 * scenes as f64 / n as f64
    );
    Ok(())
}
