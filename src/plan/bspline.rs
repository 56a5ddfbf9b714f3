//! Corner cutting with the semantics of OMPL's `PathSimplifier::smoothBSpline`
//! at its defaults, which the released pipeline runs on the AIT* path: up to
//! five rounds of subdividing every segment and moving each original
//! interior state to (prev + 2·state + next)/4 when both new motions are
//! valid; a round that moves nothing ends it.

use crate::plan::validity::Validity;

pub const BSPLINE_ROUNDS: usize = 5;

fn midpoint(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| (x + y) / 2.0).collect()
}

pub fn smooth_bspline(v: &Validity, path: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut states = path.to_vec();
    if states.len() < 3 {
        return states;
    }
    for _ in 0..BSPLINE_ROUNDS {
        let mut sub = Vec::with_capacity(states.len() * 2);
        for w in states.windows(2) {
            sub.push(w[0].clone());
            sub.push(midpoint(&w[0], &w[1]));
        }
        sub.push(states.last().expect("non-empty").clone());
        states = sub;
        let mut moved = 0;
        let mut i = 2;
        while i + 1 < states.len() {
            let cut = midpoint(
                &midpoint(&states[i - 1], &states[i]),
                &midpoint(&states[i], &states[i + 1]),
            );
            let change = crate::plan::rrt::distance(&cut, &states[i]);
            if change > f64::EPSILON
                && v.motion_valid(&states[i - 1], &cut)
                && v.motion_valid(&cut, &states[i + 1])
            {
                states[i] = cut;
                moved += 1;
            }
            i += 2;
        }
        if moved == 0 {
            break;
        }
    }
    states
}
