//! One pretraining step on the GPU, end to end, in one submit: the batch's
//! clouds (robot points at the noisy q, fresh obstacle points, gripper points
//! at the target) → the MπFormer training forward → the loss (point match +
//! 5 · collision) and its gradient → the whole backward → AdamW with global
//! clipping. One small readback: the batch's loss terms.

use rand::SeedableRng;

use crate::data::expert::ExpertSet;
use crate::error::{Error, Result};
use crate::gpu::{Gpu, Readback, Recorder};
use crate::model::any::{ModelWeights, NetWeights};
use crate::ops::dropout::{site_seed, DROPOUT};
use crate::robot::Robot;
use crate::scene::Obstacles;
use crate::train::adamw::{AdamW, AdamWOptions};
use crate::train::batch::{Example, StateSampler, TrainingBatch, INPUT_NOISE_RAD};
use crate::train::loss::{ClampGradient, LossOptions, LossTerms, TrainLoss};
use crate::train::model::TrainModel;

/// What a trainer is built with besides the model and the data.
#[derive(Clone, Debug)]
pub struct TrainerOptions {
    /// Samples per step (the paper: 50).
    pub batch: usize,
    pub adamw: AdamWOptions,
    /// Seeds the state sampler, the input noise and the dropout masks.
    pub seed: u64,
    /// The transformer's dropout (spec-models §1.2.7: 0.1).
    pub dropout: f64,
    /// The loss's gradient through the clamp (released: zero outside the limits).
    pub clamp_gradient: ClampGradient,
    /// σ of the normal noise on each input joint of `step` (released: 0.015 rad).
    pub input_noise: f64,
}

impl Default for TrainerOptions {
    fn default() -> Self {
        TrainerOptions {
            batch: 50,
            adamw: AdamWOptions::default(),
            seed: 0,
            dropout: DROPOUT,
            clamp_gradient: ClampGradient::Zero,
            input_noise: INPUT_NOISE_RAD,
        }
    }
}

pub struct Trainer {
    /// The robot batches and the loss use (its Real limits normalise joints
    /// as the model expects).
    pub robot: Robot,
    pub model: Box<dyn TrainModel>,
    pub batch: TrainingBatch,
    pub loss: TrainLoss,
    pub optimizer: AdamW,
    pub sampler: StateSampler,
    pub data: ExpertSet,
    /// The input noise's RNG (its position is checkpointed).
    pub rng: rand_chacha::ChaCha8Rng,
    readback: Readback,
    /// σ of `step`'s input noise (rad).
    input_noise: f64,
    /// Mixed into each step's dropout seed (from the run's seed).
    dropout_seed: u32,
    /// Times every dispatch of each step when set (`avoid bench train --profile`).
    pub profiler: Option<crate::gpu::Profiler>,
}

impl Trainer {
    pub fn new(
        gpu: &Gpu,
        robot: &Robot,
        weights: &ModelWeights,
        data: ExpertSet,
        opts: TrainerOptions,
    ) -> Result<Self> {
        let (batch, seed) = (opts.batch, opts.seed);
        if weights.robot_points() != robot.points.robot.len()
            || weights.target_points() != robot.points.gripper.len()
        {
            return Err(Error::invalid(
                "training config",
                format!(
                    "the model takes {} robot and {} target points; the robot's point sets hold {} and {}",
                    weights.robot_points(),
                    weights.target_points(),
                    robot.points.robot.len(),
                    robot.points.gripper.len()
                ),
            ));
        }
        crate::policy::check_model_dof(weights.dof(), robot)?;
        let max_prims = data
            .obstacles
            .iter()
            .map(|o| o.primitives().len())
            .max()
            .unwrap_or(1);
        let (model, robot) = crate::train::model::build(gpu, weights, robot, batch, opts.dropout)?;
        let tb = TrainingBatch::new(gpu, &robot, batch, max_prims, weights.obstacle_points())?;
        let loss = TrainLoss::new(
            gpu,
            &robot,
            batch,
            max_prims,
            LossOptions {
                clamp_gradient: opts.clamp_gradient,
                ..LossOptions::default()
            },
            model.delta(),
        )?;
        let optimizer = AdamW::group(gpu, &model.parameters(), opts.adamw)?;
        Ok(Trainer {
            robot,
            sampler: StateSampler::new(&data, seed)?,
            model,
            batch: tb,
            loss,
            optimizer,
            data,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7a11),
            readback: Readback::new(),
            input_noise: opts.input_noise,
            dropout_seed: (seed ^ (seed >> 32)) as u32,
            profiler: None,
        })
    }

    /// One optimiser step on the next batch of states; returns its loss terms
    /// (before the update).
    pub fn step(&mut self, gpu: &Gpu) -> Result<LossTerms> {
        let states = self.sampler.next(self.batch.batch);
        self.run(gpu, &states, self.input_noise, true)
    }

    /// One optimiser step on the given states without input noise (a fixed
    /// batch: the overfitting check).
    pub fn step_on(&mut self, gpu: &Gpu, states: &[(usize, usize)]) -> Result<LossTerms> {
        self.run(gpu, states, 0.0, true)
    }

    /// One optimiser step on explicit examples (ROPE's and DAgger's mixed
    /// batches); the states are used as given (no noise added).
    pub fn step_on_examples(&mut self, gpu: &Gpu, examples: &[Example]) -> Result<LossTerms> {
        self.batch
            .load_examples(gpu, &self.robot, &self.data, examples)?;
        self.run_loaded(gpu, examples.iter().map(|e| e.problem).collect(), true)
    }

    /// The loss on `states` without noise or an update (for validation).
    pub fn loss_on(&mut self, gpu: &Gpu, states: &[(usize, usize)]) -> Result<LossTerms> {
        self.run(gpu, states, 0.0, false)
    }

    fn run(
        &mut self,
        gpu: &Gpu,
        states: &[(usize, usize)],
        noise: f64,
        update: bool,
    ) -> Result<LossTerms> {
        self.batch
            .load(gpu, &self.robot, &self.data, states, noise, &mut self.rng)?;
        self.run_loaded(gpu, states.iter().map(|&(p, _)| p).collect(), update)
    }

    /// The step on the loaded batch, whose examples belong to `problems`.
    fn run_loaded(&mut self, gpu: &Gpu, problems: Vec<usize>, update: bool) -> Result<LossTerms> {
        let b = self.batch.batch;
        let scenes: Vec<&Obstacles> = problems.iter().map(|&p| &self.data.obstacles[p]).collect();
        self.loss.scenes.set(gpu, &scenes)?;
        let seed = (self.optimizer.steps as u32).wrapping_mul(0x9e37_79b9) ^ 0x5eed;
        self.model
            .set_dropout_seed(gpu, site_seed(seed, self.dropout_seed));
        let mut rec = match self.profiler.as_mut() {
            Some(p) => Recorder::profiled(gpu, "training step", p),
            None => Recorder::new(gpu, "training step"),
        };
        self.model.record_zero_grads(&mut rec);
        self.batch.record(gpu, &mut rec, seed);
        rec.copy(&self.batch.cloud, self.model.cloud())?;
        rec.copy(&self.batch.q, self.model.q())?;
        rec.copy(&self.batch.q, &self.loss.q)?;
        rec.copy(&self.batch.target, &self.loss.target)?;
        self.model.record_forward(&mut rec);
        self.loss.record(&mut rec);
        if update {
            rec.copy(&self.loss.grad, self.model.ddelta())?;
            self.model.record_backward(&mut rec);
            self.optimizer.record_step(gpu, &mut rec);
        }
        let t = rec.read(&self.loss.terms);
        let out = rec.run_and_read(&mut self.readback)?;
        let terms = out.get(&t);
        let pm: f64 = terms.chunks(2).map(|c| c[0] as f64).sum();
        let col: f64 = terms.chunks(2).map(|c| c[1] as f64).sum();
        Ok(LossTerms::from_sums(
            pm,
            col,
            b,
            self.loss.n_points,
            &self.loss.opts,
        ))
    }
}
