//! One scene of data generation (spec-world §5.1): an environment whose demo
//! candidates RRT-Connect connects, the candidate sets, the start/goal pairs,
//! and the expert's two trajectories per pair.

use rand::seq::SliceRandom;
use rand::Rng;

use crate::data::expert::ExpertSet;
use crate::error::Result;
use crate::plan::expert::{expert_pair, Rejection};
use crate::plan::gen::GenOptions;
use crate::plan::rrt::{rrt_connect, RrtOptions};
use crate::plan::validity::Validity;
use crate::robot::Robot;
use crate::scene::env::candidates::Candidate;
use crate::scene::env::cubby::{self, CubbyParams};
use crate::scene::env::tabletop::{self, TableTop};
use crate::scene::env::{EnvKind, EnvOptions};
use crate::scene::Obstacles;

/// Environments tried per scene before it is given up.
const MAX_ENVIRONMENTS: usize = 50;
/// Neutral candidates: NEUTRAL + U(0, 0.25) per joint, up to 50·n tries.
const NEUTRAL_SPREAD_RAD: f64 = 0.25;
/// Candidates from the two sets paired with every neutral candidate.
const NEUTRAL_PARTNERS_PER_SET: usize = 3;

/// What a scene needs to draw more candidates like its demo pair.
enum Layout {
    Cubby(CubbyParams),
    Tabletop(TableTop),
}

impl Layout {
    fn candidate(
        &self,
        robot: &Robot,
        scene: &Obstacles,
        rng: &mut impl Rng,
        opts: &EnvOptions,
    ) -> Result<Option<Candidate>> {
        match self {
            // A pocket chosen uniformly: start and goal of an additional pair may share one.
            Layout::Cubby(p) => {
                let pockets = p.pockets();
                let k = rng.random_range(0..pockets.len());
                cubby::pocket_candidate(robot, scene, &pockets[k], rng, opts)
            }
            Layout::Tabletop(top) => tabletop::table_candidate(robot, scene, top, rng, opts),
        }
    }
}

/// A scene's obstacles and its two candidate sets (the demo pair last).
pub struct Setup {
    pub obstacles: Obstacles,
    pub sets: [Vec<Vec<f64>>; 2],
}

/// `count` more candidates, or None if they cannot be found in 10× as many tries.
fn draw(
    layout: &Layout,
    robot: &Robot,
    scene: &Obstacles,
    count: usize,
    rng: &mut impl Rng,
    opts: &EnvOptions,
) -> Result<Option<Vec<Vec<f64>>>> {
    let mut out = Vec::with_capacity(count);
    for _ in 0..10 * count.max(1) {
        if out.len() == count {
            break;
        }
        if let Some(c) = layout.candidate(robot, scene, rng, opts)? {
            out.push(c.q);
        }
    }
    Ok((out.len() == count).then_some(out))
}

/// The environment and candidate sets of one scene, with `n` candidates
/// per set (official n = 7): cubby sets hold n − 1 additional candidates
/// plus the demo candidate; tabletop sets n, plus the demo one (the released
/// loop produces k + 1, spec-world §4.2).
pub fn setup(
    robot: &Robot,
    kind: EnvKind,
    n: usize,
    rng: &mut impl Rng,
    opts: &EnvOptions,
    buffer: f64,
) -> Result<Option<Setup>> {
    for _ in 0..MAX_ENVIRONMENTS {
        let found = match kind {
            EnvKind::Cubby => {
                let params = CubbyParams::sample(rng);
                let scene = params.obstacles();
                cubby::demo_pair(robot, &params, &scene, rng, opts)?
                    .map(|pair| (scene, Layout::Cubby(params), pair))
            }
            EnvKind::Tabletop => match tabletop::sample_scene(rng) {
                Some((scene, top)) => tabletop::demo_pair(robot, &scene, &top, rng, opts)?
                    .map(|pair| (scene, Layout::Tabletop(top), pair)),
                None => None,
            },
        };
        let Some((scene, layout, (start, goal))) = found else {
            continue;
        };
        if scene.cuboids.len() >= 40 || scene.cylinders.len() >= 40 {
            continue;
        }
        // The released generator keeps a scene only if RRT-Connect connects its demo pair.
        let v = Validity::new(robot, &scene, buffer);
        let ro = RrtOptions {
            seed: rng.random(),
            ..RrtOptions::default()
        };
        if rrt_connect(&v, &start.q, &goal.q, &ro).is_none() {
            continue;
        }
        let extra = match kind {
            EnvKind::Cubby => n.saturating_sub(1),
            EnvKind::Tabletop => n,
        };
        let Some(mut all) = draw(&layout, robot, &scene, 2 * extra, rng, opts)? else {
            continue;
        };
        let mut second = all.split_off(extra);
        all.push(start.q);
        second.push(goal.q);
        return Ok(Some(Setup {
            obstacles: scene,
            sets: [all, second],
        }));
    }
    Ok(None)
}

/// Up to `n` neutral candidates: NEUTRAL + U(0, 0.25)⁷, valid with the buffer.
pub fn neutral_candidates(
    v: &Validity,
    neutral: &[f64],
    n: usize,
    rng: &mut impl Rng,
) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    for _ in 0..50 * n {
        if out.len() == n {
            break;
        }
        let q: Vec<f64> = neutral
            .iter()
            .map(|x| x + rng.random_range(0.0..NEUTRAL_SPREAD_RAD))
            .collect();
        if v.is_valid(&q) {
            out.push(q);
        }
    }
    out
}

/// The start/goal pairs: every pair of set 0 × set 1, or in neutral mode the
/// n neutral candidates × (the first 3 of each shuffled set).
pub fn pairs(
    setup: &Setup,
    neutral: Option<&[Vec<f64>]>,
    rng: &mut impl Rng,
) -> Vec<(Vec<f64>, Vec<f64>)> {
    match neutral {
        None => setup.sets[0]
            .iter()
            .flat_map(|a| setup.sets[1].iter().map(move |b| (a.clone(), b.clone())))
            .collect(),
        Some(neutral) => {
            let mut partners = Vec::new();
            for set in &setup.sets {
                let mut s = set.clone();
                s.shuffle(rng);
                partners.extend(s.into_iter().take(NEUTRAL_PARTNERS_PER_SET));
            }
            neutral
                .iter()
                .flat_map(|a| partners.iter().map(move |b| (a.clone(), b.clone())))
                .collect()
        }
    }
}

/// Per-scene counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counts {
    pub pairs: usize,
    pub problems: usize,
    pub no_plan: usize,
    pub too_long: usize,
    pub invalid_sample: usize,
}

impl std::ops::AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.pairs += o.pairs;
        self.problems += o.problems;
        self.no_plan += o.no_plan;
        self.too_long += o.too_long;
        self.invalid_sample += o.invalid_sample;
    }
}

/// Everything one scene contributes: its problems (two per accepted pair) and counts.
/// Scene `index` of the run `opts` describes: its RNG is stream `index` of
/// the run's seed, so a scene is the same whichever shard or thread makes it.
pub fn generate_scene(robot: &Robot, opts: &GenOptions, index: u64) -> Result<(ExpertSet, Counts)> {
    use rayon::prelude::*;
    let (kind, buffer, expert) = (opts.env, opts.buffer, &opts.expert);
    let mut rng = crate::scene::env::problem_rng(opts.seed, index);
    let Some(setup) = setup(
        robot,
        kind,
        opts.set_size,
        &mut rng,
        &opts.env_options,
        buffer,
    )?
    else {
        return Ok((ExpertSet::default(), Counts::default()));
    };
    let v = Validity::new(robot, &setup.obstacles, buffer);
    let neutral = opts
        .neutral
        .then(|| neutral_candidates(&v, &robot.neutral, opts.set_size, &mut rng));
    let pairs = pairs(&setup, neutral.as_deref(), &mut rng);
    let pair_seeds: Vec<u64> = pairs.iter().map(|_| rng.random()).collect();
    // Pairs in parallel (each with its own seed and checker): the result does
    // not depend on the thread count.
    let results: Vec<_> = pairs
        .par_iter()
        .zip(&pair_seeds)
        .map(|((a, b), &s)| {
            let v = Validity::new(robot, &setup.obstacles, buffer);
            expert_pair(&v, a, b, expert, s)
        })
        .collect();
    let mut out = ExpertSet::default();
    let mut counts = Counts {
        pairs: pairs.len(),
        ..Counts::default()
    };
    for r in results {
        match r {
            Ok(both) => {
                for t in both {
                    out.trajectories.push(t);
                    out.obstacles.push(setup.obstacles.clone());
                    out.env.push(Some(kind));
                }
            }
            Err(Rejection::NoPlan) => counts.no_plan += 1,
            Err(Rejection::TooLong) => counts.too_long += 1,
            Err(Rejection::InvalidSample) => counts.invalid_sample += 1,
        }
    }
    counts.problems = out.len();
    Ok((out, counts))
}
