//! Joining generated files (`avoid gen merge`) and scene-disjoint splits
//! (`avoid gen split`) into the directory layout the official loader reads
//! (spec-world §5.4): `train/train.hdf5`, `val/val.hdf5`,
//! `val/mini_train.hdf5`, `val/val_pretrain.hdf5`, `test/test.hdf5`.
//!
//! A scene is identified as the released `partition_by_scene` does: by its
//! obstacle arrays scaled by 10⁶ and rounded to integers, so problems of one
//! scene never land in two splits.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rand::seq::SliceRandom;
use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::robot::Robot;
use crate::scene::Obstacles;

/// Joins `inputs` (in order) into `output`.
pub fn merge(robot: &Robot, inputs: &[PathBuf], output: &Path) -> Result<usize> {
    if inputs.is_empty() {
        return Err(Error::invalid("merge", "no input files given"));
    }
    let mut all = ExpertSet::default();
    for p in inputs {
        all.extend(ExpertSet::read(p, robot)?);
    }
    all.write(output)?;
    Ok(all.len())
}

fn scene_key(o: &Obstacles) -> Vec<i64> {
    let mut key = Vec::new();
    let mut push = |v: &[f64]| key.extend(v.iter().map(|x| (x * 1e6).round() as i64));
    for c in &o.cuboids {
        push(&c.centre);
        push(&c.dims);
        push(&c.quaternion);
    }
    for c in &o.cylinders {
        push(&c.centre);
        push(&[c.radius, c.height]);
        push(&c.quaternion);
    }
    key
}

/// Problem indices grouped by scene, scenes in order of first appearance.
pub fn scenes(set: &ExpertSet) -> Vec<Vec<usize>> {
    let mut order: HashMap<Vec<i64>, usize> = HashMap::new();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, o) in set.obstacles.iter().enumerate() {
        let g = *order.entry(scene_key(o)).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    groups
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct SplitSummary {
    pub scenes: usize,
    pub train: usize,
    pub val: usize,
    pub test: usize,
    pub mini_train: usize,
    pub files: Vec<PathBuf>,
}

/// Splits by whole scenes (shuffled with `seed`): test takes scenes until it
/// holds at least `test` of the problems, then val likewise, train the rest;
/// `mini_train` is a prefix of train's scenes about the size of val, and
/// `val_pretrain` a copy of val, as the official loader expects both.
pub fn split(
    robot: &Robot,
    input: &Path,
    out: &Path,
    val: f64,
    test: f64,
    seed: u64,
) -> Result<SplitSummary> {
    for (name, f) in [("--val", val), ("--test", test)] {
        if !(0.0..1.0).contains(&f) {
            return Err(Error::invalid(name, format!("{f}: a fraction in [0, 1)")));
        }
    }
    if val + test >= 1.0 {
        return Err(Error::invalid(
            "--val/--test",
            "leave something for training",
        ));
    }
    let set = ExpertSet::read(input, robot)?;
    let mut groups = scenes(&set);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    groups.shuffle(&mut rng);
    let n = set.len() as f64;
    let (mut test_idx, mut val_idx, mut train_groups) = (Vec::new(), Vec::new(), Vec::new());
    for g in groups {
        if (test_idx.len() as f64) < test * n {
            test_idx.extend(g);
        } else if (val_idx.len() as f64) < val * n {
            val_idx.extend(g);
        } else {
            train_groups.push(g);
        }
    }
    let mut mini = Vec::new();
    for g in &train_groups {
        if mini.len() >= val_idx.len().max(1) {
            break;
        }
        mini.extend(g.iter().copied());
    }
    let train: Vec<usize> = train_groups.iter().flatten().copied().collect();
    let files = [
        ("train/train.hdf5", &train),
        ("val/val.hdf5", &val_idx),
        ("val/val_pretrain.hdf5", &val_idx),
        ("val/mini_train.hdf5", &mini),
        ("test/test.hdf5", &test_idx),
    ];
    let mut written = Vec::new();
    for (name, idx) in files {
        let path = out.join(name);
        set.select(idx).write(&path)?;
        written.push(path);
    }
    Ok(SplitSummary {
        scenes: train_groups.len()
            + scenes(&set.select(&val_idx)).len()
            + scenes(&set.select(&test_idx)).len(),
        train: train.len(),
        val: val_idx.len(),
        test: test_idx.len(),
        mini_train: mini.len(),
        files: written,
    })
}
