//! DAgger end to end on a small problem set: the policy's colliding
//! rollouts become expert queries, every demonstration the planner returns
//! is valid under the expert's buffer and ends at its problem's goal, and
//! the aggregate (written in the official layout) holds the original
//! trajectories and the new ones. The conservative expert's 2 cm buffer
//! drops states the 5 mm expert plans from.

mod common;

use avoid_everything::data::expert::ExpertSet;
use avoid_everything::plan::expert::{ExpertOptions, Planner};
use avoid_everything::plan::validity::{Validity, CONSERVATIVE_BUFFER_M, PLANNING_BUFFER_M};
use avoid_everything::robot::Robot;
use avoid_everything::testing;
use avoid_everything::train::dagger::relabel::choose_states;
use avoid_everything::train::dagger::relabel::{relabel, Query};
use avoid_everything::train::dagger::{dagger, DaggerOptions};
use avoid_everything::train::rope::RopeOptions;

#[test]
fn states_are_chosen_evenly_before_the_collision() {
    let visited: Vec<Vec<f64>> = (0..10).map(|i| vec![i as f64]).collect();
    let firsts = |v: Vec<Vec<f64>>| v.iter().map(|s| s[0] as usize).collect::<Vec<_>>();
    assert_eq!(firsts(choose_states(&visited, 6, 3)), [0, 2, 4]);
    assert_eq!(firsts(choose_states(&visited, 2, 5)), [0, 1]);
    assert!(choose_states(&visited, 0, 5).is_empty());
    assert!(choose_states(&visited, 6, 0).is_empty());
}

#[test]
fn dagger_aggregates_valid_demonstrations() {
    let gpu = testing::gpu();
    let dir_tmp = common::TempDir::new("dagger");
    let dir = dir_tmp.path().to_path_buf();
    let robot = Robot::panda().unwrap();
    let data = dir.join("data.hdf5");
    common::synthetic_data().write(&data).unwrap();
    // As stored (f32).
    let original = ExpertSet::read(&data, &robot).unwrap();
    let init = dir.join("init.safetensors");
    // The tiny model: what is tested is the round (collide, relabel,
    // aggregate, train), not the network's size.
    testing::tiny_slow_random_policy(&init, 11);
    let opts = DaggerOptions {
        data,
        out: dir.join("run"),
        init,
        rounds: 1,
        // Four (three collide with this seed): two would do on the host
        // (one collides), too thin a margin for a GPU's rounding.
        problems_per_round: 4,
        states_per_trajectory: 3,
        steps_per_round: 1,
        batch: 4,
        rollout_batch: 4,
        conservative: false,
        expert: ExpertOptions {
            planner: Planner::RrtConnect,
            ..ExpertOptions::default()
        },
        adamw: RopeOptions::rope_adamw(),
        dropout: 0.1,
        seed: 5,
        validation: None,
    };
    let s = dagger(gpu, &robot, &opts, |_| {}).unwrap();
    let r = &s.rounds[0];
    eprintln!("{r:?}");
    assert!(r.collided > 0, "no rollout collided: nothing was tested");
    let q = &r.relabel;
    assert!(q.queries > 0);
    assert_eq!(
        q.demonstrations + q.invalid_state + q.no_plan + q.rejected_trajectory,
        q.queries
    );
    assert!(q.demonstrations > 0, "{q:?}");
    let agg = ExpertSet::read(&s.data, &robot).unwrap();
    assert_eq!(agg.len(), original.len() + q.demonstrations);
    assert_eq!(
        agg.trajectories[..original.len()],
        original.trajectories[..]
    );
    for (traj, scene) in agg.trajectories[original.len()..]
        .iter()
        .zip(&agg.obstacles[original.len()..])
    {
        let v = Validity::new(&robot, scene, PLANNING_BUFFER_M);
        assert!(traj.iter().all(|q| v.is_valid(q)), "a sample within 5 mm");
        // It ends at the goal of the original problem with this scene.
        let p = original
            .obstacles
            .iter()
            .position(|o| o == scene)
            .expect("an original scene");
        let goal = original.trajectories[p].last().unwrap();
        let end = traj.last().unwrap();
        assert!(
            end.iter().zip(goal).all(|(a, b)| (a - b).abs() < 1e-6),
            "{end:?} vs {goal:?}"
        );
    }
    assert!(dir.join("run/weights.safetensors").exists());
    assert!(
        dagger(gpu, &robot, &opts, |_| {}).is_err(),
        "a second run in the same directory"
    );
}

#[test]
fn the_conservative_expert_drops_states_within_2_cm() {
    let robot = Robot::panda().unwrap();
    let set = common::synthetic_data();
    // A start valid for the 5 mm expert but within 2 cm of its scene.
    let (p, state) = set
        .trajectories
        .iter()
        .enumerate()
        .flat_map(|(p, t)| t.iter().map(move |q| (p, q.clone())))
        .find(|(p, q)| {
            Validity::new(&robot, &set.obstacles[*p], PLANNING_BUFFER_M).is_valid(q)
                && !Validity::new(&robot, &set.obstacles[*p], CONSERVATIVE_BUFFER_M).is_valid(q)
        })
        .expect("a state between the buffers");
    let goal = set.trajectories[p].last().unwrap().clone();
    let query = [Query {
        problem: p,
        state,
        goal,
    }];
    let opts = ExpertOptions {
        planner: Planner::RrtConnect,
        ..ExpertOptions::default()
    };
    let (demos, stats) = relabel(
        &robot,
        &set.obstacles,
        &query,
        CONSERVATIVE_BUFFER_M,
        &opts,
        1,
    );
    assert!(demos.is_empty());
    assert_eq!(stats.invalid_state, 1);
    let (_, stats) = relabel(&robot, &set.obstacles, &query, PLANNING_BUFFER_M, &opts, 1);
    assert_eq!(stats.invalid_state, 0, "{stats:?}");
}
