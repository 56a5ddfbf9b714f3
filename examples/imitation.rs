//! How a trained policy imitates its expert data, and whether it looks at
//! its point cloud at all. For P problems of an expert set:
//!
//! 1. open loop: every expert state in, the predicted next q against the
//!    expert's (a model fitted to the set errs well below the expert's step).
//!    Also as the training's point-match loss (MSE + L1 over the loss points),
//!    beside three scales: standing still (Δq = 0); standing still from the
//!    state as the training noises it (the training loss of a policy that has
//!    learnt nothing but to stay put); and the floor that noise sets (the
//!    expert's own step taken from the noisy state). Split too into each
//!    trajectory's first and second half (near the target the current q tells
//!    which IK solution the expert went to);
//! 2. the same states through the training forward (`Trainer::loss_on`): its
//!    Δq̃ must equal the inference Δq̃ up to the obstacle-point draw (and, for
//!    MπFormer, BatchNorm's batch vs running statistics);
//! 3. sensitivity at the starts: how far Δq̃ moves when the target is another
//!    problem's, the obstacle points are redrawn, or all sit at the origin.
//!    The target reaches the network only through its gripper points: a
//!    model that does not move here cannot reach targets;
//! 4. closed loop from each start: distance to the target every 10 steps.
//!
//! The problems are P (`--problems`) from index `--first` of the set.
//!
//!     cargo run --release --example imitation -- WEIGHTS.safetensors DATA.hdf5 [--problems 6] [--first 0] [--draws 1]

use anyhow::{bail, Context};
use glam::DMat4;

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::gpu::Gpu;
use avoid_everything::model::any::{ModelWeights, NetWeights};
use avoid_everything::observe::robot_for;
use avoid_everything::policy::{JointDelta, Observation, Policy};
use avoid_everything::robot::Robot;
use avoid_everything::train::batch::{sample_inputs, INPUT_NOISE_RAD};
use avoid_everything::train::step::{Trainer, TrainerOptions};

type Points = Vec<Vec<[f32; 3]>>;

/// The released point-match loss between two configurations: mean squared
/// plus mean absolute coordinate difference over the loss points (`points`,
/// each in its link `frames[i]`).
fn point_match(
    robot: &Robot,
    points: &[[f32; 3]],
    frames: &[u32],
    a: &[f64],
    b: &[f64],
) -> anyhow::Result<f64> {
    let (fa, fb) = (robot.fk(a)?, robot.fk(b)?);
    let (mut sq, mut abs) = (0.0, 0.0);
    for (p, &f) in points.iter().zip(frames) {
        let local = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let d = fa[f as usize].transform_point3(local) - fb[f as usize].transform_point3(local);
        sq += d.length_squared();
        abs += d.x.abs() + d.y.abs() + d.z.abs();
    }
    let n = 3.0 * points.len() as f64;
    Ok(sq / n + abs / n)
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The problems under study and a policy over all of them at once.
struct Probe {
    gpu: Gpu,
    robot: Robot,
    weights: ModelWeights,
    set: ExpertSet,
    targets: Vec<DMat4>,
    points: Points,
    /// More obstacle-point draws: the open loop averages the predicted next
    /// q over `points` and these (`--draws K` makes K − 1 of them).
    more_draws: Vec<Points>,
    policy: Policy,
}

impl Probe {
    fn problems(&self) -> usize {
        self.set.len()
    }

    fn step(
        &mut self,
        q: &[&[f64]],
        target: &dyn Fn(usize) -> usize,
        points: &Points,
    ) -> anyhow::Result<Vec<JointDelta>> {
        let obs: Vec<Observation> = (0..self.problems())
            .map(|i| Observation {
                q: q[i],
                target: self.targets[target(i)],
                obstacle_points: &points[i],
            })
            .collect();
        Ok(self.policy.step(&self.gpu, &obs)?)
    }

    /// The expert state t of every problem (its last once t runs past it).
    fn states_at(&self, t: usize) -> Vec<&[f64]> {
        self.set
            .trajectories
            .iter()
            .map(|tr| tr[t.min(tr.len() - 1)].as_slice())
            .collect()
    }

    /// The longest trajectory's length.
    fn longest(&self) -> usize {
        self.set
            .trajectories
            .iter()
            .map(Vec::len)
            .max()
            .unwrap_or(1)
    }

    fn open_loop(&mut self) -> anyhow::Result<()> {
        let longest = self.longest();
        let points = self.points.clone();
        let (mut q_err, mut step, mut pos_err, mut n) = (0.0, 0.0, 0.0, 0usize);
        let mut per_joint = [0.0f64; 7];
        // Out of `self` for the loop (the steps borrow it mutably).
        let more_draws = std::mem::take(&mut self.more_draws);
        let loss_points = self.robot.loss_points();
        let frames = loss_points.frames(&self.robot.chain)?;
        let mut rng = avoid_everything::testing::rng(11);
        let (mut pm_pred, mut pm_still, mut pm_noise) = (0.0, 0.0, 0.0);
        // Standing still from the noisy state: the training loss of a zero Δq.
        let mut pm_still_noisy = 0.0;
        // [first half, second half] of each trajectory: (prediction, standing still, count).
        let mut halves = [(0.0, 0.0, 0usize); 2];
        for t in 0..longest - 1 {
            let states: Vec<Vec<f64>> = self.states_at(t).iter().map(|q| q.to_vec()).collect();
            let refs: Vec<&[f64]> = states.iter().map(Vec::as_slice).collect();
            let mut out = self.step(&refs, &|i| i, &points)?;
            for draw in &more_draws {
                for (o, d) in out.iter_mut().zip(self.step(&refs, &|i| i, draw)?) {
                    o.next_q
                        .iter_mut()
                        .zip(&d.next_q)
                        .for_each(|(a, b)| *a += b);
                }
            }
            let k = (1 + more_draws.len()) as f64;
            out.iter_mut()
                .for_each(|o| o.next_q.iter_mut().for_each(|a| *a /= k));
            for (i, tr) in self.set.trajectories.iter().enumerate() {
                if t + 1 < tr.len() {
                    q_err += distance(&out[i].next_q, &tr[t + 1]);
                    for (j, e) in per_joint.iter_mut().enumerate() {
                        *e += (out[i].next_q[j] - tr[t + 1][j]).abs();
                    }
                    step += distance(&tr[t + 1], &tr[t]);
                    let a = self.robot.target_pose(&out[i].next_q)?.w_axis;
                    let b = self.robot.target_pose(&tr[t + 1])?.w_axis;
                    pos_err += (a - b).truncate().length();
                    // The training's loss of a state against the expert's next one.
                    let against_next = |q: &[f64]| {
                        point_match(&self.robot, &loss_points.points, &frames, q, &tr[t + 1])
                    };
                    let pred = against_next(&out[i].next_q)?;
                    let still = against_next(&tr[t])?;
                    let half = &mut halves[usize::from(2 * t >= tr.len() - 1)];
                    *half = (half.0 + pred, half.1 + still, half.2 + 1);
                    pm_pred += pred;
                    pm_still += still;
                    // The expert's own step, taken from the state as training noises it.
                    let noisy = sample_inputs(&self.robot, tr, t, INPUT_NOISE_RAD, &mut rng)?.noisy;
                    let stepped: Vec<f64> = (0..noisy.len())
                        .map(|j| noisy[j] + tr[t + 1][j] - tr[t][j])
                        .collect();
                    let stepped = self.robot.real_limits.clamp(&stepped)?;
                    pm_noise += against_next(&stepped)?;
                    pm_still_noisy += against_next(&noisy)?;
                    n += 1;
                }
            }
        }
        let draws = 1 + more_draws.len();
        self.more_draws = more_draws;
        let n = n.max(1) as f64;
        println!(
            "open loop, {n} states, the prediction averaged over {draws} obstacle draws: |q_pred − q_expert(t+1)| {:.4} rad (expert step {:.4} rad); gripper position error {:.2} cm",
            q_err / n,
            step / n,
            100.0 * pos_err / n
        );
        println!(
            "  point-match loss of the prediction {:.5}; standing still {:.5}; the input noise's floor {:.5}",
            pm_pred / n,
            pm_still / n,
            pm_noise / n
        );
        println!(
            "  the training loss (noisy inputs) of standing still {:.5}",
            pm_still_noisy / n
        );
        for (name, (pred, still, count)) in ["first", "second"].iter().zip(halves) {
            let c = count.max(1) as f64;
            println!(
                "    {name} halves ({count} states): prediction {:.5}, standing still {:.5}",
                pred / c,
                still / c
            );
        }
        let joints: Vec<String> = per_joint.iter().map(|e| format!("{:.3}", e / n)).collect();
        println!("  mean |error| per joint (rad): {}", joints.join(" "));
        Ok(())
    }

    fn training_gap(&mut self) -> anyhow::Result<()> {
        let p = self.problems();
        let mut trainer = Trainer::new(
            &self.gpu,
            &self.robot,
            &self.weights,
            self.set.clone(),
            TrainerOptions {
                batch: p,
                dropout: 0.0,
                ..TrainerOptions::default()
            },
        )?;
        let shortest = self
            .set
            .trajectories
            .iter()
            .map(Vec::len)
            .min()
            .unwrap_or(1);
        let points = self.points.clone();
        let (mut gap, mut size, mut loss) = (0.0, 0.0, 0.0);
        for t in 0..shortest - 1 {
            let states: Vec<(usize, usize)> = (0..p).map(|i| (i, t)).collect();
            loss += trainer.loss_on(&self.gpu, &states)?.total;
            let trained = self.gpu.read(trainer.model.delta())?;
            let q: Vec<Vec<f64>> = self.states_at(t).iter().map(|q| q.to_vec()).collect();
            let refs: Vec<&[f64]> = q.iter().map(Vec::as_slice).collect();
            for (i, o) in self.step(&refs, &|i| i, &points)?.iter().enumerate() {
                let tr: Vec<f64> = trained[i * 7..i * 7 + 7]
                    .iter()
                    .map(|&v| v as f64)
                    .collect();
                gap += distance(&tr, &o.delta_normalized);
                size += distance(&o.delta_normalized, &[0.0; 7]);
            }
        }
        let steps = (shortest - 1).max(1) as f64;
        let m = steps * p as f64;
        println!(
            "training forward vs inference, {m} states: |Δq̃_train − Δq̃_infer| {:.4} (|Δq̃| {:.4}); training loss there {:.5}",
            gap / m,
            size / m,
            loss / steps
        );
        Ok(())
    }

    fn sensitivity(&mut self, rng: &mut impl rand::Rng) -> anyhow::Result<()> {
        let p = self.problems();
        let n = self.weights.obstacle_points();
        let redrawn: Points = self
            .set
            .obstacles
            .iter()
            .map(|o| o.surface_points(n, rng))
            .collect::<Result<_, _>>()?;
        let origin: Points = vec![vec![[0.0; 3]; n]; p];
        let starts: Vec<Vec<f64>> = self.states_at(0).iter().map(|q| q.to_vec()).collect();
        let q: Vec<&[f64]> = starts.iter().map(Vec::as_slice).collect();
        let points = self.points.clone();
        let base = self.step(&q, &|i| i, &points)?;
        let moved = |out: Vec<JointDelta>| {
            out.iter()
                .zip(&base)
                .map(|(a, b)| distance(&a.delta_normalized, &b.delta_normalized))
                .sum::<f64>()
                / p as f64
        };
        // With one problem there is no other target to swap in.
        let target = match p {
            1 => f64::NAN,
            _ => moved(self.step(&q, &|i| (i + p / 2) % p, &points)?),
        };
        // The gripper's point set is symmetric under a half turn about its
        // approach axis; a network that cannot tell the two apart moves ~0 here.
        let turned: Vec<DMat4> = self
            .targets
            .iter()
            .map(|t| *t * DMat4::from_rotation_z(std::f64::consts::PI))
            .collect();
        let original = std::mem::replace(&mut self.targets, turned);
        let half_turn = self.step(&q, &|i| i, &points);
        self.targets = original;
        let half_turn = moved(half_turn?);
        let draw = moved(self.step(&q, &|i| i, &redrawn)?);
        let collapsed = moved(self.step(&q, &|i| i, &origin)?);
        let size = base
            .iter()
            .map(|b| distance(&b.delta_normalized, &[0.0; 7]))
            .sum::<f64>()
            / p as f64;
        println!(
            "sensitivity at the starts (|Δq̃| {size:.4}): another problem's target moves Δq̃ by {target:.4}, \
             the target turned half a turn about its approach axis by {half_turn:.4}, \
             another obstacle draw by {draw:.4}, all obstacle points at the origin by {collapsed:.4}"
        );
        Ok(())
    }

    fn closed_loop(&mut self) -> anyhow::Result<()> {
        let longest = self.longest();
        let mut q: Vec<Vec<f64>> = self.states_at(0).iter().map(|q| q.to_vec()).collect();
        let points = self.points.clone();
        let steps = longest + 20;
        for t in 1..=steps {
            let refs: Vec<&[f64]> = q.iter().map(Vec::as_slice).collect();
            let out = self.step(&refs, &|i| i, &points)?;
            q = out.into_iter().map(|o| o.next_q).collect();
            if t % 10 == 0 || t == steps {
                let d: Vec<String> = q
                    .iter()
                    .zip(&self.targets)
                    .map(|(q, target)| {
                        let at = self.robot.target_pose(q)?.w_axis;
                        Ok(format!(
                            "{:.1}",
                            100.0 * (at - target.w_axis).truncate().length()
                        ))
                    })
                    .collect::<anyhow::Result<_>>()?;
                println!(
                    "closed loop step {t:3}: distance to target (cm) {}",
                    d.join(" ")
                );
            }
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        bail!(
            "usage: imitation WEIGHTS.safetensors DATA.hdf5 [--problems 6] [--first 0] [--draws 1]"
        );
    }
    let flag = |name: &str, default: usize| -> anyhow::Result<usize> {
        match args.iter().position(|a| a == name) {
            Some(i) => Ok(args
                .get(i + 1)
                .with_context(|| format!("{name} needs a number"))?
                .parse()?),
            None => Ok(default),
        }
    };
    let (problems, first) = (flag("--problems", 6)?, flag("--first", 0)?);
    let draws = flag("--draws", 1)?.max(1);
    let gpu = Gpu::from_env()?;
    let bytes = std::fs::read(&args[1]).with_context(|| format!("reading {}", args[1]))?;
    let weights = ModelWeights::from_safetensors(&bytes, None)?;
    let net: &dyn NetWeights = match &weights {
        ModelWeights::MpiFormer(w) => w,
        ModelWeights::MpiNets(w) => w,
    };
    let robot = robot_for(&Robot::panda()?, net.robot_points())?;
    let all = ExpertSet::read(std::path::Path::new(&args[2]), &robot)?;
    let set =
        all.select(&(first.min(all.len())..(first + problems).min(all.len())).collect::<Vec<_>>());
    if set.is_empty() {
        bail!("{} holds no problems from index {first}", args[2]);
    }
    let mut rng = avoid_everything::testing::rng(7);
    let points: Points = set
        .obstacles
        .iter()
        .map(|o| o.surface_points(weights.obstacle_points(), &mut rng))
        .collect::<Result<_, _>>()?;
    let more_draws: Vec<Points> = (1..draws)
        .map(|_| {
            set.obstacles
                .iter()
                .map(|o| o.surface_points(weights.obstacle_points(), &mut rng))
                .collect::<Result<_, _>>()
        })
        .collect::<Result<_, _>>()?;
    let targets: Vec<DMat4> = set
        .trajectories
        .iter()
        .map(|t| robot.target_pose(&t[t.len() - 1]))
        .collect::<Result<_, _>>()?;
    let policy = Policy::new(&gpu, net, &robot, set.len())?;
    let lengths: Vec<String> = set
        .trajectories
        .iter()
        .map(|t| t.len().to_string())
        .collect();
    println!(
        "{} problems, trajectory lengths {}",
        set.len(),
        lengths.join(" ")
    );
    let mut probe = Probe {
        gpu,
        robot,
        weights,
        set,
        targets,
        points,
        more_draws,
        policy,
    };
    probe.open_loop()?;
    probe.training_gap()?;
    probe.sensitivity(&mut rng)?;
    probe.closed_loop()
}
