//! Spatial blocks over one example's sources, for the host FPS and ball query.
//!
//! The sources are split at the middle of their widest axis until a block
//! holds at most a given number of points; each block keeps its bounding box.
//! A block whose box is provably farther from the new centre than what it
//! could change is skipped: FPS skips a block when no point's running distance can
//! shrink, ball query when no point can fall inside the radius. The test is
//! conservative by a margin far above f32 rounding (see [`far`]), and every
//! visited point uses exactly the twins' f32 formulas, so indices match the
//! brute-force scans bit for bit; the tie rules (lowest index) are applied on
//! original indices, whatever the block order.

/// Most points per block: FPS pays per block visited each iteration, ball
/// query per candidate point, so FPS wants bigger blocks.
pub const FPS_LEAF: usize = 128;
pub const BALL_LEAF: usize = 64;

/// A lower bound `lb` on a block's squared distance rules out `thr` when
/// `lb · SAFE > thr`: the f32 distance of any point in the box is at least
/// lb·(1 − 12·2⁻²⁴), so it is > thr too. Tiny bounds (subnormal territory) never skip.
const SAFE: f32 = 1.0 - 1e-5;
const TINY: f32 = 1e-30;

#[inline]
fn far(lb: f32, thr: f32) -> bool {
    lb > TINY && lb * SAFE > thr
}

/// Lanes of the vectorised loops; blocks are padded to a multiple of it
/// with NaN points (never within any distance, never picked).
const LANES: usize = 8;
const PAD: u32 = u32::MAX;

/// The f32 squared distance, in the twins' order: (e0² + e1²) + e2².
#[inline(always)]
fn dist2(x: f32, y: f32, z: f32, c: [f32; 3]) -> f32 {
    let (ex, ey, ez) = (x - c[0], y - c[1], z - c[2]);
    ex * ex + ey * ey + ez * ez
}

#[derive(Default)]
pub struct Tree {
    /// Build scratch: xyz and the original index (bits) in w.
    pts: Vec<[f32; 4]>,
    /// Block boundaries in `pts` while building.
    leaves: Vec<u32>,
    /// Sources in block order (blocks padded to LANES), each one's original index (PAD for padding).
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    idx: Vec<u32>,
    /// Sources in their original order (ball query's dense path).
    ox: Vec<f32>,
    oy: Vec<f32>,
    oz: Vec<f32>,
    /// Block j covers start[j] .. start[j + 1] of the block order.
    start: Vec<u32>,
    lo: [Vec<f32>; 3],
    hi: [Vec<f32>; 3],
}

impl Tree {
    /// Rebuilds over `src` (xyz of each vec4), reusing the allocations.
    pub fn build(&mut self, src: &[[f32; 4]], leaf: usize) {
        let n = src.len();
        let pts = &mut self.pts;
        pts.clear();
        pts.extend(
            src.iter()
                .enumerate()
                .map(|(i, p)| [p[0], p[1], p[2], f32::from_bits(i as u32)]),
        );
        self.leaves.clear();
        split(pts, 0, leaf.max(1), &mut self.leaves);
        self.leaves.push(n as u32);
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.z,
            &mut self.ox,
            &mut self.oy,
            &mut self.oz,
        ] {
            v.clear();
        }
        self.idx.clear();
        self.start.clear();
        for a in 0..3 {
            self.lo[a].clear();
            self.hi[a].clear();
        }
        for w in self.leaves.windows(2) {
            let leaf = &self.pts[w[0] as usize..w[1] as usize];
            self.start.push(self.x.len() as u32);
            let padded = leaf.len().div_ceil(LANES) * LANES;
            let pad = padded - leaf.len();
            self.x.extend(
                leaf.iter()
                    .map(|p| p[0])
                    .chain(std::iter::repeat_n(f32::NAN, pad)),
            );
            self.y.extend(
                leaf.iter()
                    .map(|p| p[1])
                    .chain(std::iter::repeat_n(f32::NAN, pad)),
            );
            self.z.extend(
                leaf.iter()
                    .map(|p| p[2])
                    .chain(std::iter::repeat_n(f32::NAN, pad)),
            );
            self.idx.extend(
                leaf.iter()
                    .map(|p| p[3].to_bits())
                    .chain(std::iter::repeat_n(PAD, pad)),
            );
            let (lo, hi) = bounds(leaf.iter().map(|p| [p[0], p[1], p[2]]));
            for a in 0..3 {
                self.lo[a].push(lo[a]);
                self.hi[a].push(hi[a]);
            }
        }
        self.start.push(self.x.len() as u32);
        self.ox.extend(src.iter().map(|p| p[0]));
        self.oy.extend(src.iter().map(|p| p[1]));
        self.oz.extend(src.iter().map(|p| p[2]));
    }

    /// Sources (unpadded).
    pub fn sources(&self) -> usize {
        self.ox.len()
    }

    pub fn blocks(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    #[inline]
    fn range(&self, j: usize) -> std::ops::Range<usize> {
        self.start[j] as usize..self.start[j + 1] as usize
    }

    /// Per block, a lower bound on the squared distance from `c` to its box
    /// (a NaN gap counts as 0: never skips wrongly).
    pub fn lower_bounds(&self, c: [f32; 3], lb: &mut Vec<f32>) {
        let nb = self.blocks();
        lb.clear();
        lb.resize(nb, 0.0);
        let lb = &mut lb[..nb];
        #[inline(always)]
        fn gap(lo: f32, hi: f32, c: f32) -> f32 {
            let (a, b) = (lo - c, c - hi);
            let g = if a > b { a } else { b };
            if g > 0.0 {
                g
            } else {
                0.0
            }
        }
        let (lx, ly, lz) = (&self.lo[0][..nb], &self.lo[1][..nb], &self.lo[2][..nb]);
        let (hx, hy, hz) = (&self.hi[0][..nb], &self.hi[1][..nb], &self.hi[2][..nb]);
        for j in 0..nb {
            let gx = gap(lx[j], hx[j], c[0]);
            let gy = gap(ly[j], hy[j], c[1]);
            let gz = gap(lz[j], hz[j], c[2]);
            lb[j] = gx * gx + gy * gy + gz * gz;
        }
    }
}

/// Splits at the middle of the widest axis until blocks hold ≤ `leaf` points;
/// pushes each block's first position (offset by `base`).
fn split(pts: &mut [[f32; 4]], base: usize, leaf: usize, leaves: &mut Vec<u32>) {
    let len = pts.len();
    if len <= leaf {
        leaves.push(base as u32);
        return;
    }
    let (lo, hi) = bounds(pts.iter().map(|p| [p[0], p[1], p[2]]));
    let extent = |a: usize| {
        let e = hi[a] - lo[a];
        if e.is_nan() {
            0.0
        } else {
            e
        }
    };
    let axis = (0..3).fold(0, |best, a| if extent(a) > extent(best) { a } else { best });
    let m = lo[axis] + 0.5 * extent(axis);
    // Branch-free partition (the comparison is a coin flip on real clouds).
    let mut i = 0;
    for j in 0..len {
        let below = pts[j][axis] < m;
        pts.swap(i, j);
        i += below as usize;
    }
    // All on one side (coincident points, NaNs): any split terminates.
    let mid = if i == 0 || i == len { len / 2 } else { i };
    let (left, right) = pts.split_at_mut(mid);
    split(left, base, leaf, leaves);
    split(right, base + mid, leaf, leaves);
}

/// Per-axis min and max, ignoring NaNs.
fn bounds(pts: impl Iterator<Item = [f32; 3]>) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in pts {
        for a in 0..3 {
            lo[a] = if p[a] < lo[a] { p[a] } else { lo[a] };
            hi[a] = if p[a] > hi[a] { p[a] } else { hi[a] };
        }
    }
    (lo, hi)
}

/// The largest of `v` (at least −1) and the lowest of `idx` where `v` equals
/// it (PAD when none does): the twin's arg-max rule, in lanes.
fn arg_max(v: &[f32], idx: &[u32]) -> (f32, u32) {
    let (v, idx) = (&v[..idx.len()], &idx[..v.len()]);
    let mut lane = [-1.0f32; LANES];
    let vc = v.chunks_exact(LANES);
    let tail = vc.remainder();
    for ch in vc {
        for l in 0..LANES {
            lane[l] = if ch[l] > lane[l] { ch[l] } else { lane[l] };
        }
    }
    let mut m = lane.iter().fold(-1.0f32, |m, &x| if x > m { x } else { m });
    m = tail.iter().fold(m, |m, &x| if x > m { x } else { m });
    let mut best = [PAD; LANES];
    let ic = idx.chunks_exact(LANES);
    let itail = ic.remainder();
    for (ch, ic) in v.chunks_exact(LANES).zip(ic) {
        for l in 0..LANES {
            let cand = if ch[l] == m { ic[l] } else { PAD };
            best[l] = if cand < best[l] { cand } else { best[l] };
        }
    }
    let mut bi = best.iter().fold(PAD, |a, &b| a.min(b));
    for (&x, &i) in tail.iter().zip(itail) {
        if x == m && i < bi {
            bi = i;
        }
    }
    (m, bi)
}

/// Reused buffers of one FPS level.
#[derive(Default)]
pub struct FpsScratch {
    /// Running distances, block order (−∞: skipped point or padding, never picked).
    d: Vec<f32>,
    /// Per block: largest running distance (−1 when none is live) and its
    /// lowest original index.
    bmax: Vec<f32>,
    barg: Vec<u32>,
    lb: Vec<f32>,
    /// A tournament over the blocks' (max, arg): node 1 is the root, block j
    /// the leaf `size + j`.
    tv: Vec<f32>,
    ti: Vec<u32>,
}

impl FpsScratch {
    fn tournament(&mut self) {
        let nb = self.bmax.len();
        let size = nb.next_power_of_two();
        self.tv.clear();
        self.ti.clear();
        self.tv.resize(2 * size, -1.0);
        self.ti.resize(2 * size, PAD);
        self.tv[size..size + nb].copy_from_slice(&self.bmax);
        self.ti[size..size + nb].copy_from_slice(&self.barg);
        for node in (1..size).rev() {
            self.play(node);
        }
    }

    /// Node `node` takes the better of its children (ties: lower index).
    #[inline]
    fn play(&mut self, node: usize) {
        let (a, b) = (2 * node, 2 * node + 1);
        let w = if self.tv[b] > self.tv[a] || (self.tv[b] == self.tv[a] && self.ti[b] < self.ti[a])
        {
            b
        } else {
            a
        };
        self.tv[node] = self.tv[w];
        self.ti[node] = self.ti[w];
    }

    fn set(&mut self, j: usize, v: f32, i: u32) {
        self.bmax[j] = v;
        self.barg[j] = i;
        let mut node = self.tv.len() / 2 + j;
        self.tv[node] = v;
        self.ti[node] = i;
        while node > 1 {
            node /= 2;
            self.play(node);
        }
    }
}

/// One FPS level over `src` (tree built on it): k picks from `start`, the
/// twin's rules, each pick reported as `pick(s, index)`. Afterwards `final_d`
/// reports each source's running distance (original index, init for skipped points).
#[allow(clippy::too_many_arguments)]
pub fn fps_level(
    tree: &Tree,
    src: &[[f32; 4]],
    init: f32,
    skip_r2: f32,
    start: u32,
    k: usize,
    s: &mut FpsScratch,
    mut pick: impl FnMut(usize, u32),
    mut final_d: impl FnMut(usize, f32),
) {
    let nb = tree.blocks();
    s.d.clear();
    s.d.extend((0..tree.idx.len()).map(|t| {
        let (x, y, z) = (tree.x[t], tree.y[t], tree.z[t]);
        if tree.idx[t] == PAD || x * x + y * y + z * z <= skip_r2 {
            f32::NEG_INFINITY
        } else {
            init
        }
    }));
    s.bmax.clear();
    s.barg.clear();
    for j in 0..nb {
        let r = tree.range(j);
        let (m, i) = arg_max(&s.d[r.clone()], &tree.idx[r]);
        s.bmax.push(m);
        s.barg.push(i);
    }
    s.tournament();
    pick(0, start);
    let mut last = start as usize;
    for step in 1..k {
        let p = src[last];
        let c = [p[0], p[1], p[2]];
        tree.lower_bounds(c, &mut s.lb);
        for j in 0..nb {
            if far(s.lb[j], s.bmax[j]) {
                continue;
            }
            // Some point may come closer: the twin's update over the block.
            let r = tree.range(j);
            let (x, y, z) = (&tree.x[r.clone()], &tree.y[r.clone()], &tree.z[r.clone()]);
            let d = &mut s.d[r.clone()];
            let (x, y, z) = (&x[..d.len()], &y[..d.len()], &z[..d.len()]);
            for t in 0..d.len() {
                let dd = dist2(x[t], y[t], z[t], c);
                // The twin's f32::min, NaN-free: a NaN distance keeps d.
                d[t] = if dd < d[t] { dd } else { d[t] };
            }
            let (m, i) = arg_max(d, &tree.idx[r]);
            s.set(j, m, i);
        }
        let (m, i) = (s.tv[1], s.ti[1]);
        // Nothing live: the twin keeps its initial pick, 0.
        last = if m < 0.0 { 0 } else { i as usize };
        pick(step, last as u32);
    }
    for (&d, &i) in s.d.iter().zip(&tree.idx) {
        if i != PAD {
            final_d(i as usize, if d == f32::NEG_INFINITY { init } else { d });
        }
    }
}

/// Reused buffers of ball queries.
#[derive(Default)]
pub struct BallScratch {
    lb: Vec<f32>,
    /// One bit per source: the hits of the current centre (all zero between calls).
    bits: Vec<u64>,
}

/// Points tested per mask.
const CH: usize = 64;

/// Byte t of the result is 1 when point t of the slices is strictly within r2 of c.
#[inline(always)]
fn hit_bytes(x: &[f32], y: &[f32], z: &[f32], c: [f32; 3], r2: f32, out: &mut [u8; CH]) -> usize {
    let len = x.len().min(CH);
    let (x, y, z) = (&x[..len], &y[..len], &z[..len]);
    for t in 0..len {
        out[t] = (dist2(x[t], y[t], z[t], c) < r2) as u8;
    }
    out[len..].fill(0);
    len
}

/// Calls `f(t)` for each t with a hit byte, ascending (stops when f says so).
#[inline(always)]
fn for_hits(bytes: &[u8; CH], len: usize, mut f: impl FnMut(usize) -> bool) -> bool {
    for w in 0..len.div_ceil(8) {
        let mut word = u64::from_le_bytes(bytes[8 * w..8 * w + 8].try_into().unwrap());
        while word != 0 {
            if !f(8 * w + word.trailing_zeros() as usize / 8) {
                return false;
            }
            word &= word - 1;
        }
    }
    true
}

/// The first `out.len()` sources (by index) with squared distance to `c`
/// strictly below `r2`, into `out` (unused slots `empty`); returns the count.
pub fn ball(
    tree: &Tree,
    c: [f32; 3],
    r2: f32,
    out: &mut [u32],
    empty: u32,
    s: &mut BallScratch,
) -> u32 {
    let max = out.len();
    let n = tree.sources();
    tree.lower_bounds(c, &mut s.lb);
    let candidates: usize = (0..tree.blocks())
        .map(|j| {
            if far(s.lb[j], r2) {
                0
            } else {
                tree.range(j).len()
            }
        })
        .sum();
    let mut bytes = [0u8; CH];
    // Dense balls fill up early in index order; sparse ones mark their few
    // hits in a bitmap over the indices and read it back in order.
    let kept = if candidates * candidates > max * n {
        let mut kept = 0;
        let mut j0 = 0;
        while j0 < n && kept < max {
            let j1 = (j0 + CH).min(n);
            let len = hit_bytes(
                &tree.ox[j0..j1],
                &tree.oy[j0..j1],
                &tree.oz[j0..j1],
                c,
                r2,
                &mut bytes,
            );
            for_hits(&bytes, len, |t| {
                out[kept] = (j0 + t) as u32;
                kept += 1;
                kept < max
            });
            j0 = j1;
        }
        kept
    } else {
        let words = n.div_ceil(64);
        if s.bits.len() < words {
            s.bits.resize(words, 0);
        }
        let bits = &mut s.bits[..words];
        let (mut wlo, mut whi) = (words, 0);
        for j in 0..tree.blocks() {
            if far(s.lb[j], r2) {
                continue;
            }
            let r = tree.range(j);
            let mut t0 = r.start;
            while t0 < r.end {
                let t1 = (t0 + CH).min(r.end);
                let len = hit_bytes(
                    &tree.x[t0..t1],
                    &tree.y[t0..t1],
                    &tree.z[t0..t1],
                    c,
                    r2,
                    &mut bytes,
                );
                let idx = &tree.idx[t0..t1];
                for_hits(&bytes, len, |t| {
                    // Padding is NaN, never a hit: idx is a real source.
                    let i = idx[t] as usize;
                    bits[i / 64] |= 1 << (i % 64);
                    wlo = wlo.min(i / 64);
                    whi = whi.max(i / 64);
                    true
                });
                t0 = t1;
            }
        }
        let mut kept = 0;
        for (w, word) in bits.iter_mut().enumerate().take(whi + 1).skip(wlo) {
            let mut b = std::mem::take(word);
            while b != 0 && kept < max {
                out[kept] = (w * 64) as u32 + b.trailing_zeros();
                kept += 1;
                b &= b - 1;
            }
        }
        kept
    };
    out[kept..].fill(empty);
    kept as u32
}
