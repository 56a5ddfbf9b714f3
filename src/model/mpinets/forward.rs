//! The MπNets forward on the GPU, written out as the dispatches it records:
//! sampling (FPS 512 → 128 with pointnet2_ops' rules, both ball queries) →
//! SA1, SA2 (`SaLayer` wired as pointnet2_ops: [(p_j − c_i)/r, x_j], LeakyReLU
//! after every conv) → SA3 over all 128 centres on absolute xyz (the same
//! layer with one centre at the origin whose neighbours are all the sources)
//! → fc_layer (Linear, GroupNorm + LeakyReLU, Linear, GroupNorm + LeakyReLU,
//! Linear) into the first columns of the fusion buffer → the joint encoder
//! into its last columns → the decoder → Δq̃. 31 dispatches, one submit.

use crate::error::{Error, Result};
use crate::gpu::gemm::{Activation, Gemm, GemmSpec, Operand};
use crate::gpu::{Dispatch, Gpu, GpuTensor, Recorder};
use crate::model::mpinets::{MpiNetsConfig, MpiNetsWeights};
use crate::model::net::{CloudLayout, PolicyNet};
use crate::model::sa::{Linear, SaGeometry, SaLayer, SaSpec};
use crate::model::sampling::Sampling;
use crate::ops::groupnorm::{group_norm, GroupNormShape};
use crate::robot::{JointLimits, Robot};

enum Step {
    Dispatch(Dispatch),
    Gemm(Gemm),
    Sampling,
    Sa(usize),
}

pub struct MpiNets {
    pub config: MpiNetsConfig,
    pub batch: usize,
    /// Input: [B, N, 4], xyz and the label (0 robot, 1 obstacle, 2 target) as w.
    pub cloud: GpuTensor<f32>,
    /// Input: [B, dof], joints normalised with MπNets' limits.
    pub q: GpuTensor<f32>,
    /// Stages, for parity checks: the sampling hierarchy, the three SA layers …
    pub sampling: Sampling,
    pub sa: Vec<SaLayer>,
    /// … the fusion buffer [B, pc code + joint code] …
    pub fusion: GpuTensor<f32>,
    /// … and Δq̃ [B, dof].
    pub delta: GpuTensor<f32>,
    steps: Vec<Step>,
    _keep: Vec<GpuTensor<f32>>,
    _keep_u32: [GpuTensor<u32>; 2],
}

/// Wᵀ and the bias of a Linear, uploaded.
fn upload(gpu: &Gpu, l: &Linear, what: &str) -> Result<(GpuTensor<f32>, GpuTensor<f32>)> {
    Ok((
        gpu.tensor(
            &format!("{what} Wᵀ"),
            &[l.inputs, l.outputs],
            &l.transposed(),
        )?,
        gpu.tensor(&format!("{what} bias"), &[l.outputs], &l.bias)?,
    ))
}

/// Rows of width `width` starting at column `offset` of a [B, stride] buffer.
fn columns(offset: usize, stride: usize) -> Operand {
    Operand {
        offset,
        row_stride: stride,
        col_stride: 1,
        batch_stride: 0,
    }
}

impl MpiNets {
    pub fn new(gpu: &Gpu, w: &MpiNetsWeights, batch: usize) -> Result<Self> {
        w.validate()?;
        let c = w.config.clone();
        if batch == 0 {
            return Err(Error::invalid("MπNets batch", "must be at least 1"));
        }
        let n = c.points();
        let cloud = gpu.zeros::<f32>("cloud", &[batch, n, 4]);
        let q = gpu.zeros::<f32>("q", &[batch, c.dof()]);
        let sampling = Sampling::new(gpu, &cloud, &c.sampling_shape(batch))?;
        let mut steps = vec![Step::Sampling];
        let convs = |i: usize| [0, 1, 2].map(|l| w.conv(i, l));
        let mut sa: Vec<SaLayer> = Vec::new();
        for i in 0..2 {
            let geometry = SaGeometry::level(&sampling, i)?;
            let layer = if i == 0 {
                // SA1's feature is the label: the cloud's w column.
                let label = columns(3, 4);
                SaLayer::build(
                    gpu,
                    &convs(0),
                    SaSpec::mpinets(c.sa_radii[0]),
                    geometry,
                    &cloud,
                    (&cloud, Some(label)),
                    None,
                )?
            } else {
                SaLayer::build(
                    gpu,
                    &convs(1),
                    SaSpec::mpinets(c.sa_radii[1]),
                    geometry,
                    &sampling.centres[0],
                    (&sa[0].features, None),
                    None,
                )?
            };
            sa.push(layer);
            steps.push(Step::Sa(i));
        }
        // SA3, group-all: one centre at the origin per example, every SA2 centre
        // its neighbour, so the relative positions are the absolute ones.
        let k2 = c.sa_centres[1];
        let origin = gpu.zeros::<f32>("group-all centre", &[batch, 1, 4]);
        let all: Vec<u32> = (0..batch).flat_map(|_| 0..k2 as u32).collect();
        let all = gpu.tensor("group-all neighbours", &[batch, 1, k2], &all)?;
        let full = gpu.tensor("group-all counts", &[batch], &vec![k2 as u32; batch])?;
        let group_all = SaGeometry {
            batch,
            n: k2,
            k: 1,
            slots: k2,
            centres: &origin,
            nbr: &all,
            nbr_offset: 0,
            count: &full,
            count_offset: 0,
        };
        let spec3 = SaSpec {
            pos_scale: 1.0,
            ..SaSpec::mpinets(1.0)
        };
        sa.push(SaLayer::build(
            gpu,
            &convs(2),
            spec3,
            group_all,
            &sampling.centres[1],
            (&sa[1].features, None),
            None,
        )?);
        steps.push(Step::Sa(2));

        let mut keep = vec![origin];
        let fc = c.fc;
        let joint_width = *c.joint_encoder.last().expect("validated");
        let fusion_width = fc[3] + joint_width;
        let fusion = gpu.zeros::<f32>("fusion", &[batch, fusion_width]);
        // fc_layer.
        let mut input = sa[2].features.clone_handle();
        for l in 0..3 {
            let (wt, b) = upload(gpu, &w.fc(l), &format!("fc {l}"))?;
            let mut spec = GemmSpec::new(batch, fc[l], fc[l + 1]).with_bias();
            let out = if l < 2 {
                gpu.zeros::<f32>("fc hidden", &[batch, fc[l + 1]])
            } else {
                spec.c = columns(0, fusion_width);
                fusion.clone_handle()
            };
            steps.push(Step::Gemm(Gemm::new(
                gpu,
                spec,
                &input,
                &wt,
                Some(&b),
                &out,
            )?));
            if l < 2 {
                let (gamma, beta) = w.group_norm(l);
                let gamma = gpu.tensor("group norm γ", &[fc[l + 1]], gamma)?;
                let beta = gpu.tensor("group norm β", &[fc[l + 1]], beta)?;
                let normed = gpu.zeros::<f32>("fc normed", &[batch, fc[l + 1]]);
                let shape = GroupNormShape {
                    rows: batch,
                    channels: fc[l + 1],
                    groups: c.groups,
                    activation: Activation::LeakyRelu,
                };
                steps.push(Step::Dispatch(group_norm(
                    gpu, &out, shape, &gamma, &beta, &normed,
                )?));
                keep.extend([out, gamma, beta]);
                input = normed;
            }
            keep.extend([wt, b]);
        }
        keep.push(input);
        // The joint encoder into the fusion buffer's last columns, then the decoder.
        let chain = |key: &str,
                     widths: &[usize],
                     from: &GpuTensor<f32>,
                     from_view: Operand,
                     to: &GpuTensor<f32>,
                     to_view: Operand,
                     keep: &mut Vec<GpuTensor<f32>>,
                     steps: &mut Vec<Step>|
         -> Result<()> {
            let layers = widths.len() - 1;
            let mut src = from.clone_handle();
            let mut src_view = from_view;
            for l in 0..layers {
                let last = l + 1 == layers;
                let (wt, b) = upload(gpu, &w.mlp(key, l), key)?;
                let mut spec = GemmSpec::new(batch, widths[l], widths[l + 1]).with_bias();
                spec.a = src_view;
                let out = if last {
                    spec.c = to_view;
                    to.clone_handle()
                } else {
                    spec = spec.activation(Activation::LeakyRelu);
                    gpu.zeros::<f32>(key, &[batch, widths[l + 1]])
                };
                steps.push(Step::Gemm(Gemm::new(gpu, spec, &src, &wt, Some(&b), &out)?));
                keep.extend([wt, b, src]);
                src = out;
                src_view = columns(0, widths[l + 1]);
            }
            keep.push(src);
            Ok(())
        };
        let dof = c.dof();
        let delta = gpu.zeros::<f32>("delta q", &[batch, dof]);
        chain(
            "feature_encoder",
            &c.joint_encoder,
            &q,
            columns(0, dof),
            &fusion,
            columns(fc[3], fusion_width),
            &mut keep,
            &mut steps,
        )?;
        chain(
            "decoder",
            &c.decoder,
            &fusion,
            columns(0, fusion_width),
            &delta,
            columns(0, dof),
            &mut keep,
            &mut steps,
        )?;
        Ok(MpiNets {
            config: c,
            batch,
            cloud,
            q,
            sampling,
            sa,
            fusion,
            delta,
            steps,
            _keep: keep,
            _keep_u32: [all, full],
        })
    }

    /// Records one forward (the inputs must already be written).
    pub fn record(&self, rec: &mut Recorder) -> Result<()> {
        for step in &self.steps {
            match step {
                Step::Dispatch(d) => rec.dispatch(d),
                Step::Gemm(g) => g.record(rec),
                Step::Sampling => self.sampling.record(rec),
                Step::Sa(i) => self.sa[*i].record(rec),
            }
        }
        Ok(())
    }
}

impl PolicyNet for MpiNets {
    fn batch(&self) -> usize {
        self.batch
    }
    fn layout(&self) -> CloudLayout {
        CloudLayout {
            robot: self.config.robot_points,
            obstacles: self.config.obstacle_points,
            target: self.config.target_points,
        }
    }
    fn cloud(&self) -> &GpuTensor<f32> {
        &self.cloud
    }
    fn joints(&self) -> &GpuTensor<f32> {
        &self.q
    }
    fn delta(&self) -> &GpuTensor<f32> {
        &self.delta
    }
    fn record(&self, rec: &mut Recorder) -> Result<()> {
        MpiNets::record(self, rec)
    }
    fn limits(&self, robot: &Robot) -> JointLimits {
        mpinets_limits(robot)
    }
    fn count_edges(&mut self, gpu: &crate::gpu::Gpu) -> Result<Vec<crate::model::sa::EdgeCount>> {
        self.sa
            .iter_mut()
            .map(|layer| layer.count_edges(gpu))
            .collect()
    }
    fn describe(&self) -> String {
        let c = &self.config;
        format!("MπNets ({} points, fc {:?})", c.points(), c.fc)
    }
}

/// MπNets' normalisation limits: robofin v0.0.1's Real limits, whose joint 6
/// lower limit is 0.05 (robofin 0.0.4.4, and our Real limits, have 0.5).
/// A quirk of the Panda's: other arms keep their Real limits.
pub fn mpinets_limits(robot: &Robot) -> JointLimits {
    let mut l = robot.real_limits.clone();
    if robot.dof() == crate::robot::PANDA_DOF {
        l.lower[5] = 0.05;
    }
    l
}
