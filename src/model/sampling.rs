//! The geometry of MπFormer's PointNet++ encoder on the GPU: the FPS hierarchy
//! (6272 → 1568 → 392 → 98) and every level's ball query, two dispatches in
//! all. Both depend on positions only, never on features, so they run ahead of
//! the set-abstraction layers (`model::sa`), which read the centres and
//! neighbour lists this writes.
//!
//! Layout: level l's centres are their own tensor [B, k_l, 4] (the next level's
//! sources); the FPS indices, neighbour lists and counts of all levels share
//! one tensor each, level l a contiguous block ([B, k_l], [B, k_l, S], [B, k_l])
//! at the offsets in [`Level`].

use bytemuck::{Pod, Zeroable};

use crate::error::{Error, Result};
use crate::gpu::{groups_for, uniform, Access, Dispatch, Gpu, GpuTensor, KernelDesc, Recorder};
use crate::model::fps::{kept, FpsRule, FpsStart};

mod host;
mod kd;

const FPS_COMMON: &str = include_str!("../../shaders/fps_common.wgsl");
const FPS_TREE: &str = include_str!("../../shaders/fps.wgsl");
const FPS_SUBGROUP: &str = include_str!("../../shaders/fps_subgroup.wgsl");

/// How each FPS iteration finds the workgroup's furthest source: a tree in
/// workgroup memory (any adapter) or subgroup operations (fewer barriers in
/// FPS's ~2,000 sequential iterations; adapters with SUBGROUP). Both pick
/// the same index; the host has one twin for both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FpsReduction {
    Tree,
    Subgroup,
}

impl FpsReduction {
    /// Subgroups where the adapter has them.
    pub fn for_gpu(gpu: &Gpu) -> Self {
        if gpu.features().contains(wgpu::Features::SUBGROUP) {
            FpsReduction::Subgroup
        } else {
            FpsReduction::Tree
        }
    }
}
const BALL: &str = include_str!("../../shaders/ball_query.wgsl");

/// Levels the kernels bind (the official encoder has three).
pub const MAX_LEVELS: usize = 3;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FpsParams {
    batch: u32,
    levels: u32,
    n0: u32,
    _pad: u32,
    k: [u32; 4],
    idx_offset: [u32; 4],
    init_dist: f32,
    skip_r2: f32,
    _pad1: [u32; 2],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct BallParams {
    batch: u32,
    levels: u32,
    n0: u32,
    max_neighbours: u32,
    k: [u32; 4],
    r2: [f32; 4],
    nbr_offset: [u32; 4],
    count_offset: [u32; 4],
}

/// What to sample: `n` points per example, then each level keeps
/// ceil(ratio · its sources) (or `counts[l]`) and gathers up to
/// `max_neighbours` within its radius, by `rule`'s FPS.
#[derive(Clone, Debug)]
pub struct SamplingShape {
    pub batch: usize,
    pub n: usize,
    pub ratio: f64,
    /// Centres per level instead of the ratio (MπNets: 512, 128).
    pub counts: Option<Vec<usize>>,
    pub rule: FpsRule,
    /// One radius per level (1 to 3 levels).
    pub radii: Vec<f32>,
    pub max_neighbours: usize,
}

/// One level: `n` sources and `k` centres per example, and where its blocks
/// start in the shared index, neighbour and count tensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Level {
    pub n: usize,
    pub k: usize,
    pub radius: f32,
    pub idx_offset: usize,
    pub nbr_offset: usize,
    pub count_offset: usize,
}

/// One level read back: indices [B·k], neighbours [B·k·S], counts [B·k].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LevelLists {
    pub idx: Vec<u32>,
    pub nbr: Vec<u32>,
    pub count: Vec<u32>,
}

pub struct Sampling {
    pub batch: usize,
    pub max_neighbours: usize,
    pub levels: Vec<Level>,
    /// Level l's centre positions [B, k_l, 4], in FPS order (w copied from the source).
    pub centres: Vec<GpuTensor<f32>>,
    pub idx: GpuTensor<u32>,
    pub nbr: GpuTensor<u32>,
    pub count: GpuTensor<u32>,
    starts: GpuTensor<u32>,
    fps: Dispatch,
    ball: Dispatch,
    _keep: Vec<GpuTensor<f32>>,
}

fn four<T: Copy + Default>(values: impl Iterator<Item = T>) -> [T; 4] {
    let mut out = [T::default(); 4];
    for (slot, v) in out.iter_mut().zip(values) {
        *slot = v;
    }
    out
}

impl Sampling {
    /// Binds both kernels to `pos` [B, n, 4]. Starts at index 0 on every level.
    pub fn new(gpu: &Gpu, pos: &GpuTensor<f32>, shape: &SamplingShape) -> Result<Self> {
        Self::with_reduction(gpu, pos, shape, FpsReduction::for_gpu(gpu))
    }

    /// As `new`, with FPS's reduction chosen (the tests run both).
    pub fn with_reduction(
        gpu: &Gpu,
        pos: &GpuTensor<f32>,
        shape: &SamplingShape,
        reduction: FpsReduction,
    ) -> Result<Self> {
        if reduction == FpsReduction::Subgroup
            && !gpu.is_host()
            && !gpu.features().contains(wgpu::Features::SUBGROUP)
        {
            return Err(Error::invalid(
                "FPS reduction",
                "subgroups need an adapter with the SUBGROUP feature",
            ));
        }
        let SamplingShape {
            batch,
            n,
            ratio,
            ref counts,
            rule,
            ref radii,
            max_neighbours: s,
        } = *shape;
        if counts.as_ref().is_some_and(|c| c.len() != radii.len()) {
            return Err(Error::invalid(
                "sampling",
                "needs one centre count per radius",
            ));
        }
        if batch == 0 || n == 0 || radii.is_empty() || radii.len() > MAX_LEVELS || s == 0 {
            return Err(Error::invalid(
                "sampling",
                format!(
                    "needs a batch, points, 1 to {MAX_LEVELS} levels and neighbour slots; \
                     got batch {batch}, n {n}, {} levels, {s} slots",
                    radii.len()
                ),
            ));
        }
        if let Some(r) = radii.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
            return Err(Error::invalid(
                "ball query radius",
                format!("{r} is not positive"),
            ));
        }
        if pos.len() < batch * n * 4 {
            return Err(Error::shape(
                "sampling positions",
                format!("{batch}×{n} vec4"),
                format!("{} floats", pos.len()),
            ));
        }
        let mut levels = Vec::with_capacity(radii.len());
        let (mut sources, mut idx_len, mut nbr_len) = (n, 0, 0);
        for (l, &radius) in radii.iter().enumerate() {
            let k = counts
                .as_ref()
                .map_or_else(|| kept(sources, ratio), |c| c[l]);
            if k == 0 || k > sources {
                return Err(Error::invalid(
                    "FPS centres",
                    format!("level {l} keeps {k} of {sources} points"),
                ));
            }
            levels.push(Level {
                n: sources,
                k,
                radius,
                idx_offset: idx_len,
                nbr_offset: nbr_len,
                count_offset: idx_len,
            });
            idx_len += batch * k;
            nbr_len += batch * k * s;
            sources = k;
        }
        let limit = gpu.limits().max_storage_buffer_binding_size;
        let nbr_bytes = (nbr_len * 4) as u64;
        if nbr_bytes > limit {
            return Err(Error::invalid(
                "sampling batch",
                format!(
                    "batch {batch} needs {} MiB of neighbour lists in one binding; \
                     the adapter allows {} MiB — use a smaller batch",
                    nbr_bytes >> 20,
                    limit >> 20
                ),
            ));
        }
        let centres: Vec<GpuTensor<f32>> = levels
            .iter()
            .map(|l| gpu.zeros::<f32>("sampling centres", &[batch, l.k, 4]))
            .collect();
        let idx = gpu.zeros::<u32>("fps indices", &[idx_len]);
        let nbr = gpu.zeros::<u32>("ball neighbours", &[nbr_len]);
        let count = gpu.zeros::<u32>("ball counts", &[idx_len]);
        let starts = gpu.zeros::<u32>("fps starts", &[levels.len(), batch]);
        let work = gpu.zeros::<f32>("fps sources and distances", &[batch, n, 4]);
        // One dummy per unused level: FPS binds them read-write, and a
        // read-write buffer may not be bound twice.
        let dummies: Vec<GpuTensor<f32>> = (levels.len()..MAX_LEVELS)
            .map(|_| gpu.zeros::<f32>("unused level", &[4]))
            .collect();
        let bound: Vec<&GpuTensor<f32>> = centres.iter().chain(&dummies).collect();

        let (entry, sources): (_, &'static [&'static str]) = match reduction {
            FpsReduction::Tree => ("fps", &[FPS_COMMON, FPS_TREE]),
            FpsReduction::Subgroup => ("fps_subgroup", &[FPS_COMMON, FPS_SUBGROUP]),
        };
        let fps_kernel = gpu.kernel(&KernelDesc::plain(
            entry,
            sources,
            &[
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::fps,
        ))?;
        let u = |v: usize| v as u32;
        let fps_params = uniform(
            gpu,
            "fps params",
            &FpsParams {
                batch: u(batch),
                levels: u(levels.len()),
                n0: u(n),
                _pad: 0,
                k: four(levels.iter().map(|l| u(l.k))),
                idx_offset: four(levels.iter().map(|l| u(l.idx_offset))),
                init_dist: rule.constants().0,
                skip_r2: rule.constants().1,
                _pad1: [0; 2],
            },
        );
        let ks: Vec<String> = levels.iter().map(|l| l.k.to_string()).collect();
        let fps = fps_kernel
            .dispatch(
                gpu,
                format!("fps {n}→{}", ks.join("→")),
                &[
                    pos.buffer(),
                    work.buffer(),
                    idx.buffer(),
                    starts.buffer(),
                    bound[0].buffer(),
                    bound[1].buffer(),
                    bound[2].buffer(),
                    &fps_params,
                ],
                [u(batch), 1, 1],
            )?
            // One pick per sample of every level, each a reduction across the
            // workgroup: the chain a GPU cannot parallelise.
            .with_serial(levels.iter().map(|l| u(l.k)).sum());

        let ball_kernel = gpu.kernel(&KernelDesc::plain(
            "ball_query",
            &[BALL],
            &[
                Access::Read,
                Access::Read,
                Access::Read,
                Access::Read,
                Access::ReadWrite,
                Access::ReadWrite,
                Access::Uniform,
            ],
            host::ball_query,
        ))?;
        let ball_params = uniform(
            gpu,
            "ball params",
            &BallParams {
                batch: u(batch),
                levels: u(levels.len()),
                n0: u(n),
                max_neighbours: u(s),
                k: four(levels.iter().map(|l| u(l.k))),
                r2: four(levels.iter().map(|l| l.radius * l.radius)),
                nbr_offset: four(levels.iter().map(|l| u(l.nbr_offset))),
                count_offset: four(levels.iter().map(|l| u(l.count_offset))),
            },
        );
        let total_centres: usize = levels.iter().map(|l| l.k).sum();
        let ball = ball_kernel.dispatch(
            gpu,
            "ball_query",
            &[
                pos.buffer(),
                bound[0].buffer(),
                bound[1].buffer(),
                bound[2].buffer(),
                nbr.buffer(),
                count.buffer(),
                &ball_params,
            ],
            [groups_for(total_centres, 64), u(batch), 1],
        )?;
        let sampling = Sampling {
            batch,
            max_neighbours: s,
            levels,
            centres,
            idx,
            nbr,
            count,
            starts,
            fps,
            ball,
            _keep: std::iter::once(work).chain(dummies).collect(),
        };
        sampling.set_start(gpu, FpsStart::First)?;
        Ok(sampling)
    }

    /// Sets where FPS starts, per level and example (a seeded start draws
    /// level l's starts with seed + l).
    pub fn set_start(&self, gpu: &Gpu, start: FpsStart) -> Result<()> {
        gpu.write(&self.starts, &self.start_indices(start).concat())
    }

    /// Per level and example, the starts `set_start(start)` writes.
    pub fn start_indices(&self, start: FpsStart) -> Vec<Vec<u32>> {
        self.levels
            .iter()
            .enumerate()
            .map(|(l, level)| match start {
                FpsStart::Seeded(seed) => {
                    FpsStart::Seeded(seed.wrapping_add(l as u64)).starts(self.batch, level.n)
                }
                first => first.starts(self.batch, level.n),
            })
            .collect()
    }

    /// FPS down every level, then every ball query: two dispatches.
    pub fn record(&self, rec: &mut Recorder) {
        rec.dispatch(&self.fps);
        rec.dispatch(&self.ball);
    }

    /// Level `l`'s indices, neighbour lists and counts, read back.
    pub fn read_level(&self, gpu: &Gpu, l: usize) -> Result<LevelLists> {
        let level = self
            .levels
            .get(l)
            .ok_or_else(|| Error::invalid("sampling level", format!("{l} does not exist")))?;
        let (b, s) = (self.batch, self.max_neighbours);
        let (idx, nbr, count) = (
            gpu.read(&self.idx)?,
            gpu.read(&self.nbr)?,
            gpu.read(&self.count)?,
        );
        let block = |v: &[u32], at: usize, len: usize| v[at..at + len].to_vec();
        Ok(LevelLists {
            idx: block(&idx, level.idx_offset, b * level.k),
            nbr: block(&nbr, level.nbr_offset, b * level.k * s),
            count: block(&count, level.count_offset, b * level.k),
        })
    }
}

/// Each `#[repr(C)]` struct here against the WGSL struct it mirrors.
#[cfg(test)]
mod wgsl_layout {
    use super::*;
    use crate::gpu::layout::assert_mirrors_wgsl;

    #[test]
    fn structs_mirror_the_wgsl() {
        assert_mirrors_wgsl!(
            FpsParams,
            "FpsParams",
            &[FPS_COMMON, FPS_TREE],
            [batch, levels, n0, k, idx_offset, init_dist, skip_r2]
        );
        assert_mirrors_wgsl!(
            BallParams,
            "BallParams",
            &[BALL],
            [
                batch,
                levels,
                n0,
                max_neighbours,
                k,
                r2,
                nbr_offset,
                count_offset
            ]
        );
    }
}
