//! The released pipeline's "python" shortcut pass (spec-world §5.2): for as
//! many iterations as the path has states, pick two random distinct indices
//! i < j (each pair tried once); if the straight segment between them is
//! valid throughout, delete the states strictly between them. The released
//! pass interpolates at 0.1 rad (`SHORTCUT_RESOLUTION_RAD`); we check at the
//! checker's motion resolution, because states between 0.1 rad checks were
//! the main source of stored samples in collision (and so of rejected pairs).

use rand::{Rng, SeedableRng};

use crate::plan::validity::Validity;

/// The released pass's interpolation step (rad, max over joints).
pub const SHORTCUT_RESOLUTION_RAD: f64 = 0.1;

pub fn shortcut(v: &Validity, path: &[Vec<f64>], seed: u64) -> Vec<Vec<f64>> {
    let mut path = path.to_vec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut tried = std::collections::HashSet::new();
    for _ in 0..path.len() {
        if path.len() < 3 {
            break;
        }
        let (a, b) = (
            rng.random_range(0..path.len()),
            rng.random_range(0..path.len()),
        );
        let (i, j) = (a.min(b), a.max(b));
        // A pair is tried once per path (a shortcut makes a new path).
        if j <= i + 1 || !tried.insert((i, j)) {
            continue;
        }
        if v.motion_valid(&path[i], &path[j]) {
            path.drain(i + 1..j);
            tried.clear();
        }
    }
    path
}

/// Total joint-space length of a path (Euclidean per segment).
pub fn length(path: &[Vec<f64>]) -> f64 {
    path.windows(2)
        .map(|w| {
            w[0].iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}
