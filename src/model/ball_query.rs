//! Ball query: for each centre, the first `max_neighbours` sources by index
//! with squared distance strictly below r², and the count kept. The CPU twin of
//! the kernel (`shaders/ball_query.wgsl`, bound by `model::sampling`).

/// Marks an unused neighbour slot (the SA kernels skip it).
pub use crate::ops::sa::EMPTY;

pub mod cpu {
    use super::EMPTY;

    /// One example: neighbours [k, max] (EMPTY-padded) and counts [k].
    pub fn ball_query(
        points: &[[f32; 3]],
        centres: &[u32],
        radius: f32,
        max: usize,
    ) -> (Vec<u32>, Vec<u32>) {
        let r2 = radius * radius;
        let mut nbr = vec![EMPTY; centres.len() * max];
        let mut count = vec![0u32; centres.len()];
        for (i, &ci) in centres.iter().enumerate() {
            let c = points[ci as usize];
            let mut kept = 0;
            for (j, p) in points.iter().enumerate() {
                if kept == max {
                    break;
                }
                let e = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
                if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < r2 {
                    nbr[i * max + kept] = j as u32;
                    kept += 1;
                }
            }
            count[i] = kept as u32;
        }
        (nbr, count)
    }
}
