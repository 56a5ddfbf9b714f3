//! MπFormer's configuration (spec-models §1.2 with the validation box's
//! scaling rules: SA3's last width, the FF width (4·d), the encoding size and
//! the head width follow d_model).

use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MpiFormerConfig {
    pub d_model: usize,
    pub n_layers: usize,
    pub n_heads: usize,
    pub ff_width: usize,
    pub robot_points: usize,
    pub obstacle_points: usize,
    pub target_points: usize,
    /// Per-point feature width (label + id embeddings).
    pub feature_dim: usize,
    /// [[lo x, y, z], [hi x, y, z]]: normalises the positional encoding only.
    pub pc_bounds: [[f32; 3]; 2],
    pub sa_radii: [f32; 3],
    pub sa_ratio: f64,
    pub max_neighbours: usize,
    /// The arm's joints: the joint token's input and the head's output width.
    /// Metadata written before arms varied has none (the Panda's 7), and a
    /// 7-joint config writes none, so those files stay byte for byte as they were.
    #[serde(default = "panda_dof", skip_serializing_if = "is_panda_dof")]
    pub dof: usize,
}

pub(crate) fn panda_dof() -> usize {
    crate::robot::PANDA_DOF
}

pub(crate) fn is_panda_dof(dof: &usize) -> bool {
    *dof == crate::robot::PANDA_DOF
}

impl Default for MpiFormerConfig {
    /// The paper's model: d 512, 8 layers, 8 heads, FF 2048, 2048 / 4096 / 128 points.
    fn default() -> Self {
        MpiFormerConfig {
            d_model: 512,
            n_layers: 8,
            n_heads: 8,
            ff_width: 2048,
            robot_points: 2048,
            obstacle_points: 4096,
            target_points: 128,
            feature_dim: 4,
            pc_bounds: [[-1.5, -1.5, -0.1], [1.5, 1.5, 1.5]],
            sa_radii: [0.05, 0.3, 0.5],
            sa_ratio: 0.25,
            max_neighbours: 64,
            dof: panda_dof(),
        }
    }
}

impl MpiFormerConfig {
    /// The sampling its SA layers run on (torch_cluster's FPS, ball query
    /// at the SA radii), for a batch of `batch` clouds.
    pub fn sampling_shape(&self, batch: usize) -> crate::model::sampling::SamplingShape {
        crate::model::sampling::SamplingShape {
            batch,
            n: self.points(),
            ratio: self.sa_ratio,
            counts: None,
            rule: crate::model::fps::FpsRule::TorchCluster,
            radii: self.sa_radii.to_vec(),
            max_neighbours: self.max_neighbours,
        }
    }

    /// A small model for tests: d 64, 2 layers, 8 heads of 8, a 800-point cloud.
    pub fn small() -> Self {
        MpiFormerConfig {
            d_model: 64,
            n_layers: 2,
            ff_width: 256,
            robot_points: 256,
            obstacle_points: 512,
            target_points: 32,
            ..Self::default()
        }
    }

    /// A small model on the robot's own point sets (2048 robot, 128 target)
    /// with 512 obstacle points: d 64, 2 layers, FF 256. Tests and `--small` benchmarks.
    pub fn small_on_robot() -> Self {
        MpiFormerConfig {
            d_model: 64,
            n_layers: 2,
            ff_width: 256,
            obstacle_points: 512,
            ..Self::default()
        }
    }

    pub fn points(&self) -> usize {
        self.robot_points + self.obstacle_points + self.target_points
    }

    /// Points entering each SA layer and leaving the last: 6272 → 1568 → 392 → 98.
    pub fn sa_points(&self) -> [usize; 4] {
        let k = |n: usize| crate::model::fps::kept(n, self.sa_ratio);
        let n0 = self.points();
        [n0, k(n0), k(k(n0)), k(k(k(n0)))]
    }

    /// Tokens: the point tokens, the joint token, the action token.
    pub fn tokens(&self) -> usize {
        self.sa_points()[3] + 2
    }

    /// Channel lists of the three SA MLPs.
    pub fn sa_channels(&self) -> [[usize; 4]; 3] {
        [
            [self.feature_dim + 3, 64, 64, 64],
            [64 + 3, 128, 128, 256],
            [256 + 3, 256, 512, self.d_model],
        ]
    }

    pub fn head_dim(&self) -> usize {
        self.d_model / self.n_heads
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| Err(Error::invalid("MπFormer config", why));
        crate::robot::check_dof("MπFormer config dof", self.dof)?;
        if self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return bad(format!(
                "d_model {} is not divisible by {} heads",
                self.d_model, self.n_heads
            ));
        }
        if !self.d_model.is_multiple_of(4) || !self.ff_width.is_multiple_of(4) {
            return bad(format!(
                "d_model {} and ff_width {} must be multiples of 4",
                self.d_model, self.ff_width
            ));
        }
        if self.n_layers == 0 || self.robot_points == 0 || self.points() < 8 {
            return bad("needs at least one layer and some points".into());
        }
        // Negated so that NaN bounds are refused too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if (0..3).any(|c| !(self.pc_bounds[1][c] > self.pc_bounds[0][c])) {
            return bad(format!("pc_bounds {:?} are empty", self.pc_bounds));
        }
        Ok(())
    }
}
