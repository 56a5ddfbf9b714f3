//! MπNets' configuration: the paper's model and a small one for tests. The
//! widths are all in the state dict; the point counts, centres and radii are
//! not (an official state dict gets the paper's).

use crate::error::{Error, Result};

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MpiNetsConfig {
    pub robot_points: usize,
    pub obstacle_points: usize,
    pub target_points: usize,
    /// FPS centres of SA1 and SA2.
    pub sa_centres: [usize; 2],
    pub sa_radii: [f32; 2],
    /// Ball-query slots (pointnet2_ops' nsample).
    pub max_neighbours: usize,
    /// Channel lists of the three SA MLPs (inputs include the 3 xyz).
    pub sa_channels: [[usize; 4]; 3],
    /// fc_layer widths: SA3's output, the two GroupNorm'd layers, the pc code.
    pub fc: [usize; 4],
    pub groups: usize,
    /// feature_encoder widths, the arm's dof (the Panda's 7) first.
    pub joint_encoder: Vec<usize>,
    /// decoder widths: pc code + joint code first, the arm's dof last.
    pub decoder: Vec<usize>,
}

impl MpiNetsConfig {
    /// The sampling its SA layers run on (pointnet2_ops' FPS at the fixed
    /// centre counts, ball query at the SA radii), for `batch` clouds.
    pub fn sampling_shape(&self, batch: usize) -> crate::model::sampling::SamplingShape {
        crate::model::sampling::SamplingShape {
            batch,
            n: self.points(),
            ratio: 0.25,
            counts: Some(self.sa_centres.to_vec()),
            rule: crate::model::fps::FpsRule::Pointnet2,
            radii: self.sa_radii.to_vec(),
            max_neighbours: self.max_neighbours,
        }
    }
}

impl Default for MpiNetsConfig {
    /// The paper's model: 2048 / 4096 / 128 points, 19.1 M parameters.
    fn default() -> Self {
        MpiNetsConfig {
            robot_points: 2048,
            obstacle_points: 4096,
            target_points: 128,
            sa_centres: [512, 128],
            sa_radii: [0.05, 0.3],
            max_neighbours: 128,
            sa_channels: [[4, 64, 64, 64], [67, 128, 128, 256], [259, 512, 512, 1024]],
            fc: [1024, 4096, 2048, 2048],
            groups: 16,
            joint_encoder: vec![7, 32, 64, 128, 128, 64],
            decoder: vec![2112, 512, 256, 128, 7],
        }
    }
}

impl MpiNetsConfig {
    /// A small model on the robot's own point sets (2048 robot, 128 target)
    /// with 512 obstacle points, narrow widths. Tests and `--small` benchmarks.
    pub fn small_on_robot() -> Self {
        MpiNetsConfig {
            obstacle_points: 512,
            sa_centres: [256, 64],
            sa_channels: [[4, 16, 16, 16], [19, 32, 32, 64], [67, 64, 64, 128]],
            fc: [128, 256, 128, 128],
            decoder: vec![192, 64, 32, 16, 7],
            ..Self::default()
        }
    }

    pub fn points(&self) -> usize {
        self.robot_points + self.obstacle_points + self.target_points
    }

    /// The arm's joints: the joint encoder's input width (= the decoder's output).
    pub fn dof(&self) -> usize {
        self.joint_encoder.first().copied().unwrap_or(0)
    }

    /// This config for an arm of `dof` joints: the joint encoder's input and
    /// the decoder's output widths.
    pub fn with_dof(mut self, dof: usize) -> Self {
        if let Some(w) = self.joint_encoder.first_mut() {
            *w = dof;
        }
        if let Some(w) = self.decoder.last_mut() {
            *w = dof;
        }
        self
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| Err(Error::invalid("MπNets config", why));
        let [s1, s2, s3] = self.sa_channels;
        if s1[0] != 4 || s2[0] != s1[3] + 3 || s3[0] != s2[3] + 3 || self.fc[0] != s3[3] {
            return bad(format!(
                "SA channels {:?} and fc {:?} do not chain (SA1 takes xyz + label)",
                self.sa_channels, self.fc
            ));
        }
        let (je, de) = (&self.joint_encoder, &self.decoder);
        crate::robot::check_dof("MπNets joint encoder input", self.dof())?;
        if de.last() != je.first()
            || de.first() != Some(&(self.fc[3] + je.last().copied().unwrap_or(0)))
            || je.len() < 2
            || de.len() < 2
        {
            return bad(format!(
                "joint encoder {je:?} and decoder {de:?} must run dof → … and pc code + joint code → … → dof"
            ));
        }
        if self.groups == 0
            || !self.fc[1].is_multiple_of(self.groups)
            || !self.fc[2].is_multiple_of(self.groups)
        {
            return bad(format!(
                "fc widths {:?} do not split into {} groups",
                self.fc, self.groups
            ));
        }
        let c = self.sa_centres;
        if c[0] == 0 || c[0] > self.points() || c[1] == 0 || c[1] > c[0] || self.max_neighbours == 0
        {
            return bad(format!("centres {c:?} of {} points", self.points()));
        }
        Ok(())
    }
}
