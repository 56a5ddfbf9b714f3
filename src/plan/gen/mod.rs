//! `avoid gen`: expert data at scale (spec-world §5). Scene `s` of a run
//! draws everything from stream `s` of the run's seed, so shards (`s mod n
//! = i`) are disjoint, their union is the unsharded run, and neither the
//! thread count nor interruptions change a byte.
//!
//! A run directory holds `gen.json` (the options, checked on resume), one
//! `scenes/scene_NNNNNNN.json` per finished scene (its counts) next to its
//! `scene_NNNNNNN.hdf5` (its problems, absent when it has none), and the
//! joined file (`all_data.hdf5`, or `shard_I_of_N.hdf5` for a shard). Every
//! file is written to a temporary name and renamed, so an interrupted run
//! leaves only whole files, and a rerun skips the scenes already done.

pub mod scene;
pub mod split;

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::plan::expert::ExpertOptions;
use crate::robot::Robot;
use crate::scene::env::{EnvKind, EnvOptions};

pub use scene::Counts;

/// Which part of the scenes this process makes: scenes s with s mod count = index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };
}

impl std::str::FromStr for Shard {
    type Err = Error;
    /// "i/n" with 0 ≤ i < n.
    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::invalid("--shard", format!("{s:?}: expected i/n with 0 ≤ i < n"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<u64>().map_err(|_| bad())?,
            n.trim().parse::<u64>().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

#[derive(Clone, Copy, Debug)]
pub struct GenOptions {
    pub env: EnvKind,
    /// Neutral-start problems (7 neutral candidates × 6 partners).
    pub neutral: bool,
    /// Scenes of the whole run (all shards).
    pub scenes: u64,
    pub seed: u64,
    pub shard: Shard,
    /// Candidates per set (official 7).
    pub set_size: usize,
    /// Scene buffer of planning and of every stored sample (official 5 mm).
    pub buffer: f64,
    pub env_options: EnvOptions,
    pub expert: ExpertOptions,
}

impl GenOptions {
    pub fn new(env: EnvKind, scenes: u64, seed: u64) -> Self {
        GenOptions {
            env,
            neutral: false,
            scenes,
            seed,
            shard: Shard::WHOLE,
            set_size: 7,
            buffer: crate::plan::validity::PLANNING_BUFFER_M,
            env_options: EnvOptions::default(),
            expert: ExpertOptions::default(),
        }
    }

    /// What decides the output: a resumed run must match it.
    fn manifest(&self) -> serde_json::Value {
        let e = &self.expert;
        serde_json::json!({
            "format": 1,
            "env": self.env,
            "neutral": self.neutral,
            "scenes": self.scenes,
            "seed": self.seed,
            "shard": format!("{}/{}", self.shard.index, self.shard.count),
            "set_size": self.set_size,
            "buffer": self.buffer,
            "ik_retries": self.env_options.ik_retries,
            "pose_samples": self.env_options.pose_samples,
            "planner": e.planner,
            "rrt_star_iterations": e.rrt_star.max_iterations,
            "rrt_star_convergence_window": e.rrt_star.convergence_window,
            "rrt_connect_iterations": e.rrt_connect.max_iterations,
            "smoothing_iterations": e.smooth.iterations,
            "timing": e.smooth.timing,
            "max_samples": e.max_samples,
            "smooth_attempts": e.smooth_attempts,
        })
    }

    fn scene_indices(&self) -> Vec<u64> {
        (0..self.scenes)
            .filter(|s| s % self.shard.count == self.shard.index)
            .collect()
    }

    /// The joined file's name.
    pub fn output_name(&self) -> String {
        if self.shard == Shard::WHOLE {
            "all_data.hdf5".into()
        } else {
            format!("shard_{}_of_{}.hdf5", self.shard.index, self.shard.count)
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub scenes: usize,
    /// Scenes found finished from an earlier run.
    pub resumed: usize,
    /// Scenes with no environment found (after 50 tries) or no accepted pair.
    pub empty_scenes: usize,
    pub counts: Counts,
    pub seconds: f64,
    /// Problems per hour of the scenes made by this run.
    pub problems_per_hour: f64,
    pub output: PathBuf,
}

fn scene_path(dir: &Path, s: u64, ext: &str) -> PathBuf {
    dir.join("scenes").join(format!("scene_{s:07}.{ext}"))
}

fn check_manifest(dir: &Path, opts: &GenOptions) -> Result<()> {
    let path = dir.join("gen.json");
    let want = opts.manifest();
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let have: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Format {
            what: path.display().to_string(),
            message: e.to_string(),
        })?;
        if have != want {
            return Err(Error::invalid(
                "--out",
                format!(
                    "{} holds a run made with other options ({have}); this run has {want}: use another directory",
                    dir.display()
                ),
            ));
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(&want).expect("json");
    crate::fsutil::write_atomic(&path, text.as_bytes())
}

fn read_counts(path: &Path) -> Result<Counts> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Format {
        what: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Makes (or finishes) the run in `dir`; `progress` is called per finished scene.
pub fn run(
    robot: &Robot,
    opts: &GenOptions,
    dir: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Summary> {
    use rayon::prelude::*;
    if opts.set_size == 0 {
        return Err(Error::invalid("--set-size", "must be at least 1"));
    }
    check_manifest(dir, opts)?;
    let began = Instant::now();
    let indices = opts.scene_indices();
    let pending: Vec<u64> = indices
        .iter()
        .copied()
        .filter(|&s| !scene_path(dir, s, "json").exists())
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(indices.len() - pending.len());
    progress(
        done.load(std::sync::atomic::Ordering::Relaxed),
        indices.len(),
    );
    let made: Vec<Counts> = pending
        .par_iter()
        .map(|&s| -> Result<Counts> {
            let (set, counts) = scene::generate_scene(robot, opts, s)?;
            if !set.is_empty() {
                set.write(&scene_path(dir, s, "hdf5"))?;
            }
            // The counts last: a scene is finished once they exist.
            let text = serde_json::to_string(&counts).expect("json");
            crate::fsutil::write_atomic(&scene_path(dir, s, "json"), text.as_bytes())?;
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(n, indices.len());
            Ok(counts)
        })
        .collect::<Result<_>>()?;
    let seconds = began.elapsed().as_secs_f64();
    let made_problems: usize = made.iter().map(|c| c.problems).sum();

    // Join every scene of the shard, in scene order.
    let (mut all, mut counts, mut empty) = (ExpertSet::default(), Counts::default(), 0);
    for &s in &indices {
        let c = read_counts(&scene_path(dir, s, "json"))?;
        if c.problems > 0 {
            all.extend(ExpertSet::read(&scene_path(dir, s, "hdf5"), robot)?);
        } else {
            empty += 1;
        }
        counts += c;
    }
    let output = dir.join(opts.output_name());
    all.write(&output)?;
    Ok(Summary {
        scenes: indices.len(),
        resumed: indices.len() - pending.len(),
        empty_scenes: empty,
        counts,
        seconds,
        problems_per_hour: made_problems as f64 / seconds.max(1e-9) * 3600.0,
        output,
    })
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.counts;
        writeln!(
            f,
            "{} scenes ({} resumed, {} without problems): {} pairs → {} problems; rejected pairs: {} unplanned, {} over 60 samples, {} with an invalid sample",
            self.scenes, self.resumed, self.empty_scenes, c.pairs, c.problems, c.no_plan, c.too_long, c.invalid_sample
        )?;
        write!(
            f,
            "{:.1} s for the scenes made now ({:.0} problems/hour); wrote {}",
            self.seconds,
            self.problems_per_hour,
            self.output.display()
        )
    }
}
