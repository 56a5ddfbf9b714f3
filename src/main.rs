//! `avoid`: the command line. Thin: parse, call the library, print
//! (`cli/`: the benchmarks' flags and runners).

mod cli;

use std::path::PathBuf;

use anyhow::{Context, Result};
use avoid_everything::progress;
use clap::{Parser, Subcommand};

use avoid_everything::fsutil::write_atomic;
use avoid_everything::gpu::{list_adapters, AdapterChoice, Gpu, GpuInfo};
use avoid_everything::model::any::ModelWeights;
use avoid_everything::model::fps::FpsStart;
use avoid_everything::model::weights::MpiFormerWeights;
use avoid_everything::robot::{Robot, RobotFiles};
use avoid_everything::scene::env::{EnvKind, EnvOptions};
use avoid_everything::scene::ProblemSet;
use avoid_everything::train::finetune::{CorrectionOptimizer, DaggerArgs, RopeArgs};
use cli::bench::BenchCommand;

#[derive(Parser)]
#[command(
    name = "avoid",
    version,
    about = "Avoid Everything (MπFormer + ROPE) on wgpu"
)]
struct Cli {
    /// Which device to run on: auto (a GPU if there is one, else the host),
    /// gpu, software (the WGSL on Mesa lavapipe) or cpu (the host device:
    /// every kernel as native Rust on this CPU, no Vulkan driver needed).
    #[arg(long, global = true, env = "AVOID_ADAPTER", default_value = "auto")]
    adapter: AdapterChoice,

    /// The robot: a folder with robot.toml (assets/panda/ is the form), a
    /// robot.toml, or a cuRobo robot config (.yml). Default: the shipped Panda.
    #[arg(long, global = true, env = "AVOID_ROBOT", value_name = "DIR|FILE")]
    robot: Option<PathBuf>,

    /// Threads of the host device and of the CPU work (default: all cores;
    /// RAYON_NUM_THREADS is honoured too).
    #[arg(long, global = true, value_parser = avoid_everything::args::count)]
    threads: Option<usize>,

    /// Print only results (no progress).
    #[arg(short, long, global = true)]
    quiet: bool,

    #[command(subcommand)]
    command: Command,
}

/// The command line, with negative numbers taken as values everywhere, so
/// that `--steps -3` is refused by the flag's range ("must be a whole
/// number") rather than read as an unknown flag `-3`.
fn parse_cli() -> Cli {
    use clap::{CommandFactory, FromArgMatches};
    fn numbers_as_values(cmd: clap::Command) -> clap::Command {
        cmd.mut_args(|a| {
            // Only for arguments that take a value (clap asserts it).
            let takes = a.get_action().takes_values();
            a.allow_negative_numbers(takes)
        })
        .mut_subcommands(numbers_as_values)
    }
    let matches = numbers_as_values(Cli::command()).get_matches();
    Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

#[derive(Subcommand)]
enum Command {
    /// Describe the adapter (name, backend, driver, compute features and limits).
    Info {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The robot: forward kinematics, point sets, sphere models.
    Robot {
        #[command(subcommand)]
        which: RobotCommand,
    },
    /// Generate problems (cubby or tabletop) and a picture of each.
    Scene {
        #[arg(long, default_value = "cubby")]
        env: EnvKind,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 1, value_parser = avoid_everything::args::count)]
        count: usize,
        /// Folder for problems.json and problem_NNNN.png.
        #[arg(long)]
        out: PathBuf,
        /// Collision-free IK retries per candidate (official: 1000).
        #[arg(long, default_value_t = 1000, value_parser = avoid_everything::args::count)]
        ik_retries: usize,
        /// Skip the pictures.
        #[arg(long)]
        no_pictures: bool,
        /// Also what a randomised depth camera sees of each problem: the
        /// depth image, the segmentation, the cloud beside the true scene.
        #[arg(long)]
        depth: bool,
    },
    /// One MπFormer or MπNets step on a saved observation → delta_q; the
    /// weights say which model. Or, when the file holds `obstacle_points`, one
    /// control-loop policy step (as `Policy::step` and the Python package).
    Infer {
        #[arg(long)]
        weights: PathBuf,
        /// safetensors with the forward arguments: MπFormer point_cloud [B,N,3],
        /// point_cloud_labels [B,N,1], q [B,7], bounds [2,3]; MπNets xyz [B,N,4], q [B,7].
        /// Or a policy step: obstacle_points f32 [B,N,3], q f64 [B,7] (radians),
        /// target f64 [B,4,4] (row-major) → next_q, delta, delta_normalized.
        #[arg(long)]
        input: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Attention heads, for official state dicts (which carry no config).
        #[arg(long, value_parser = avoid_everything::args::count)]
        heads: Option<usize>,
        /// Start FPS at seeded random indices (as the official random_start=True)
        /// instead of index 0.
        #[arg(long)]
        fps_seed: Option<u64>,
    },
    /// Roll out the policy on every problem of a set and report the paper's
    /// metrics (SR, SCR, RSR) beside the released code's.
    Eval {
        #[arg(long)]
        weights: PathBuf,
        /// problems.json (ours) or an .hdf5 file in the official layout.
        #[arg(long)]
        problems: PathBuf,
        /// Problems rolled out at once.
        #[arg(long, default_value_t = 16, value_parser = avoid_everything::args::count)]
        batch: usize,
        /// Folder for eval.md, eval.json and problems.csv.
        #[arg(long, default_value = "eval-out")]
        out: PathBuf,
        /// Attention heads, for official state dicts (which carry no config).
        #[arg(long, value_parser = avoid_everything::args::count)]
        heads: Option<usize>,
        /// Seed of the obstacle points (and of the depth cameras).
        #[arg(long, default_value_t = 0)]
        observation_seed: u64,
        /// full: points on the primitives; depth: also one randomised depth
        /// camera per problem, reported beside the fully observed numbers.
        #[arg(long, default_value = "full")]
        observation: Observation,
    },
    /// ROPE's batched half: roll the policy out from expert states, correct the
    /// colliding states on the GPU, write the corrected examples.
    RopeCollect {
        #[arg(long)]
        weights: PathBuf,
        /// An .hdf5 file in the official layout with expert trajectories
        /// (global_solutions or hybrid_solutions).
        #[arg(long)]
        data: PathBuf,
        /// The corrected examples (safetensors).
        #[arg(long)]
        out: PathBuf,
        /// Expert states rolled out at once (the released code's b).
        #[arg(long, default_value_t = 10, value_parser = avoid_everything::args::count)]
        batch: usize,
        /// At most this many expert states, drawn at random.
        #[arg(long, default_value_t = 1000, value_parser = avoid_everything::args::count)]
        max_states: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// released: a fresh Adam each iteration (≈ 1 mrad sign steps, as the
        /// released code); adam: Adam with persistent state (the paper's).
        #[arg(long, default_value = "released")]
        optimizer: CorrectionOptimizer,
        /// Attention heads, for official state dicts (which carry no config).
        #[arg(long, value_parser = avoid_everything::args::count)]
        heads: Option<usize>,
    },
    /// ROPE fine-tuning: roll the latest policy out from expert states, correct
    /// its collisions, train on K = r·b corrections + b − K expert examples per update.
    Rope(RopeArgs),
    /// DAgger: roll the policy out on training problems, ask the expert for
    /// demonstrations from the states before each collision, fine-tune on the aggregate.
    Dagger(DaggerArgs),
    /// A real depth frame → the obstacle points a policy takes: back-project,
    /// crop to the workspace, cut the robot out (at --q), downsample.
    DepthCloud {
        /// 16-bit PNG in millimetres, or safetensors with `depth` [H, W] float32 metres.
        #[arg(long)]
        depth: PathBuf,
        /// JSON: {"intrinsics": {width, height, fx, fy, cx, cy}, "pose": {position, quaternion}}
        /// with the camera pose in the robot's base frame (x right, y down, z forward).
        #[arg(long)]
        camera: PathBuf,
        /// The robot's configuration when the frame was taken (radians, comma-separated).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        q: Vec<f64>,
        #[arg(long, default_value_t = 4096, value_parser = avoid_everything::args::count)]
        points: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Voxel-filter first (edge in metres), then downsample uniformly.
        #[arg(long, value_parser = avoid_everything::args::positive_f32)]
        voxel: Option<f32>,
        /// safetensors with `points` [N, 3].
        #[arg(long)]
        out: PathBuf,
    },
    /// Write seeded random (untrained) MπFormer weights with their config.
    InitWeights {
        #[arg(long)]
        out: PathBuf,
        /// The demo's small model (d 64, 2 layers, 512 robot and 512 obstacle points).
        #[arg(long)]
        small: bool,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Check every kernel on this adapter against its host twin (policy steps, a rollout, training steps); exits non-zero on any failure. auto: a hardware GPU, else lavapipe.
    Selftest {
        /// The paper's models for the policy steps (the small ones otherwise).
        #[arg(long)]
        paper: bool,
        /// Batch of the policy steps.
        #[arg(long, default_value_t = 2, value_parser = avoid_everything::args::count)]
        batch: usize,
        /// Largest error allowed, as a fraction of each output's largest magnitude.
        #[arg(long, default_value_t = avoid_everything::gpu::twin::DEFAULT_TOLERANCE, value_parser = avoid_everything::args::positive)]
        tolerance: f64,
        /// Only the reference fixtures, not the twin check of the workloads.
        #[arg(long)]
        parity_only: bool,
        /// A PyTorch reference fixture to check too (tools/reference/*_reference.py, --config full for the paper's models); repeatable.
        #[arg(long)]
        fixture: Vec<PathBuf>,
        /// Also write the report (markdown) here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The demo: a built-in problem set, batched rollouts, metrics, pictures.
    Demo {
        /// Problems per environment (cubby and tabletop).
        #[arg(long, default_value_t = 2, value_parser = avoid_everything::args::count)]
        per_env: usize,
        /// Roll out this weights file instead of the shipped default model.
        #[arg(long, conflicts_with = "untrained")]
        weights: Option<PathBuf>,
        /// Seeded random weights instead of a trained model (the engine without a policy).
        #[arg(long)]
        untrained: bool,
        /// With --untrained, their size. auto: the paper's model on a GPU, a small one on a CPU device.
        #[arg(long, default_value = "auto", requires = "untrained")]
        model: avoid_everything::demo::DemoModel,
        /// Folder for the pictures.
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        #[arg(long)]
        no_pictures: bool,
    },
    /// Expert data: generated scenes, planned and smoothed problems, in the official HDF5 layout.
    Gen(GenArgs),
    /// Pretrain MπFormer on an expert file (official layout) on the GPU, with checkpoints.
    Train {
        /// Settings from a TOML file (keys as the flags, with underscores);
        /// flags given here override it.
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        settings: avoid_everything::train::config::TrainSettings,
        /// Continue the run in --out.
        #[arg(long)]
        resume: bool,
    },
    /// Run a benchmark and print its table.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct GenArgs {
    #[command(subcommand)]
    action: Option<GenAction>,
    #[arg(long, default_value = "tabletop")]
    env: EnvKind,
    /// Neutral-start problems: 7 neutral configurations × 6 candidates per scene.
    #[arg(long)]
    neutral: bool,
    /// Scenes of the whole run (all shards together).
    #[arg(long, default_value_t = 4, value_parser = avoid_everything::args::count_u64)]
    scenes: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// This process's part, i/n: scenes s with s mod n = i (for job arrays).
    #[arg(long, default_value = "0/1")]
    shard: avoid_everything::plan::gen::Shard,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = avoid_everything::args::count)]
    jobs: Option<usize>,
    /// Run directory (resumed if it holds a run with the same options).
    #[arg(long, default_value = "gen-out")]
    out: PathBuf,
    /// Candidates per set (official 7: 49 cubby pairs, 64 tabletop pairs).
    #[arg(long, default_value_t = 7, value_parser = avoid_everything::args::count)]
    set_size: usize,
    #[arg(long, default_value = "rrt-star")]
    planner: avoid_everything::plan::expert::Planner,
    /// RRT* iteration budget per pair.
    #[arg(long, default_value_t = 6000, value_parser = avoid_everything::args::count)]
    plan_iterations: usize,
    /// strict: cubics keep the velocity/acceleration limits; released: the released timing.
    #[arg(long, default_value = "strict")]
    timing: avoid_everything::plan::smooth::Timing,
    /// Smoothings tried per direction before a pair is rejected (released: 1).
    #[arg(long, default_value_t = 3, value_parser = avoid_everything::args::count)]
    smooth_attempts: usize,
    /// Scene buffer of planning and of every stored sample (m).
    #[arg(long, default_value_t = 0.005, value_parser = avoid_everything::args::non_negative)]
    buffer: f64,
    /// Collision-free IK retries per candidate pose (official 1000).
    #[arg(long, default_value_t = 1000, value_parser = avoid_everything::args::count)]
    ik_retries: usize,
}

#[derive(Subcommand)]
enum GenAction {
    /// Join files of the official layout (shards, runs) into one.
    Merge {
        #[arg(long)]
        out: PathBuf,
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// Scene-disjoint train/val/test files in the official loader's layout.
    Split {
        input: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Share of problems for validation.
        #[arg(long, default_value_t = 0.05, value_parser = avoid_everything::args::share)]
        val: f64,
        /// Share of problems for testing.
        #[arg(long, default_value_t = 0.05, value_parser = avoid_everything::args::share)]
        test: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Observation {
    Full,
    Depth,
}

fn dagger(
    args: DaggerArgs,
    adapter: avoid_everything::gpu::AdapterChoice,
    quiet: bool,
) -> Result<()> {
    use avoid_everything::train::dagger;
    let gpu = Gpu::new(adapter)?;
    let robot = the_robot()?;
    let opts = args.options();
    let bar = progress::spinner(quiet);
    let summary = dagger::dagger(&gpu, &robot, &opts, |m| bar.set_message(m.to_string()))?;
    bar.finish_and_clear();
    println!("| round | rollouts | collided | queries | demonstrations | invalid state | no plan | rejected | trajectories | mean loss |");
    println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in &summary.rounds {
        let q = &r.relabel;
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.5} |",
            r.round,
            r.rollouts,
            r.collided,
            q.queries,
            q.demonstrations,
            q.invalid_state,
            q.no_plan,
            q.rejected_trajectory,
            r.trajectories,
            r.mean_loss
        );
    }
    print_validations(&summary.validations, "step");
    println!(
        "{} steps in {:.1} s; weights in {}, aggregated data in {}",
        summary.steps,
        summary.seconds,
        summary.weights.display(),
        summary.data.display()
    );
    Ok(())
}

/// One line per validation rollout of a training run (`unit`: step or update).
fn print_validations(rows: &[avoid_everything::train::run::ValidationRow], unit: &str) {
    for v in rows {
        let s = &v.summary;
        println!(
            "validation at {unit} {}: {} problems, SR {:.1} %, RSR {:.1} %, collision rate {:.1} %, position error {:.2} cm (closest {:.2} cm)",
            v.step, s.problems, s.success_rate, s.reaching_success_rate, s.collision_rate,
            s.mean_position_error_cm, s.mean_closest_position_cm
        );
    }
}

fn rope(args: RopeArgs, adapter: avoid_everything::gpu::AdapterChoice, quiet: bool) -> Result<()> {
    use avoid_everything::train::rope;
    let gpu = Gpu::new(adapter)?;
    let robot = the_robot()?;
    let opts = args.options();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    let bar = progress::bar(quiet, opts.updates as usize);
    let summary = rope::rope(&gpu, &robot, &opts, &stop, |it| {
        progress::advance_to(&bar, it.step);
        bar.set_message(format!(
            "iteration {}: {} collided, {} corrected",
            it.iteration, it.collided, it.corrected
        ));
    })?;
    bar.finish_and_clear();
    println!(
        "{} iterations, {} updates{}{}: {} rollouts, {} collided, {} corrected, {} corrections failed; {:.1} s; weights in {}",
        summary.iterations,
        summary.updates,
        summary.resumed_at.map_or(String::new(), |s| format!(" (resumed at {s})")),
        if summary.interrupted { " (interrupted; checkpoint written)" } else { "" },
        summary.rolled_out,
        summary.collided,
        summary.corrected,
        summary.correction_failed,
        summary.seconds,
        summary.weights.display()
    );
    print_validations(&summary.validations, "update");
    Ok(())
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Print the named link frames, the target-frame pose (the Panda's right_gripper) and, with
    /// --spheres, the collision spheres at a configuration, as JSON.
    Fk {
        /// The joint angles in radians, comma-separated (default: the neutral pose).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        q: Option<Vec<f64>>,
        #[arg(long)]
        spheres: bool,
    },
    /// Re-sample the robot's point sets from its sphere model and write them.
    Points {
        #[arg(long, default_value = "assets/panda/points.safetensors")]
        out: PathBuf,
        /// Seed (default: the one in robot.toml, which made the shipped file).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Fit collision spheres to a URDF's <collision> geometry (boxes,
    /// cylinders, spheres, capsules, STL meshes) and write them as cuRobo YAML.
    Spheres {
        #[arg(long)]
        urdf: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// How far a sphere may reach beyond its shape, metres.
        #[arg(long, default_value_t = avoid_everything::robot::fit_spheres::DEFAULT_MAX_ERROR, value_parser = avoid_everything::args::positive)]
        max_error: f64,
    },
}

/// Every output path of the command, checked (and its folder made) before
/// any work starts. Run directories (train, rope, dagger, gen) are checked
/// when their lock is taken, which is also before the work.
fn check_outputs(command: &Command) -> Result<()> {
    use avoid_everything::fsutil::{prepare_out_dir, prepare_out_file};
    match command {
        Command::Infer { out, .. }
        | Command::RopeCollect { out, .. }
        | Command::DepthCloud { out, .. }
        | Command::InitWeights { out, .. } => prepare_out_file(out)?,
        Command::Selftest { out: Some(out), .. } => prepare_out_file(out)?,
        Command::Eval { out, .. } | Command::Scene { out, .. } => prepare_out_dir(out)?,
        Command::Demo {
            out, no_pictures, ..
        } if !no_pictures => prepare_out_dir(out)?,
        Command::Bench { which } => prepare_out_file(which.json())?,
        Command::Robot {
            which: RobotCommand::Spheres { out, .. },
        } => prepare_out_file(out)?,
        _ => {}
    }
    Ok(())
}

/// `--robot`, set once from the command line before any command runs: every
/// command that touches a robot loads it through `the_robot`.
static ROBOT_PATH: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();

fn the_robot() -> Result<Robot> {
    Ok(Robot::load(ROBOT_PATH.get().and_then(|p| p.as_deref()))?)
}

fn main() -> Result<()> {
    let cli = parse_cli();
    ROBOT_PATH.set(cli.robot.clone()).expect("set once");
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
            .context("starting the worker threads")?;
    }
    check_outputs(&cli.command)?;
    match cli.command {
        Command::Info { json } => info(cli.adapter, json),
        Command::Robot { which } => robot(which),
        Command::Infer {
            weights,
            input,
            out,
            heads,
            fps_seed,
        } => {
            let gpu = Gpu::new(cli.adapter)?;
            let w = load_weights(&weights, heads)?;
            let observation =
                std::fs::read(&input).with_context(|| format!("reading {}", input.display()))?;
            let start = fps_seed.map_or(FpsStart::First, FpsStart::Seeded);
            use avoid_everything::policy::replay;
            let bytes = if replay::is_step_observation(&observation) {
                replay::step_file(&gpu, &w, &the_robot()?, &observation)
            } else {
                avoid_everything::model::infer::infer(&gpu, &w, &observation, start)
            }
            .with_context(|| format!("running {}", input.display()))?;
            write_atomic(&out, &bytes)?;
            if !cli.quiet {
                eprintln!("wrote {}", out.display());
            }
            Ok(())
        }
        Command::Eval {
            weights,
            problems,
            batch,
            out,
            heads,
            observation_seed,
            observation,
        } => {
            let gpu = Gpu::new(cli.adapter)?;
            let w = load_weights(&weights, heads)?;
            eval(
                &gpu,
                &w,
                &weights,
                &problems,
                (batch, &out),
                observation_seed,
                observation,
                cli.quiet,
            )
        }
        Command::RopeCollect {
            weights,
            data,
            out,
            batch,
            max_states,
            seed,
            optimizer,
            heads,
        } => {
            let gpu = Gpu::new(cli.adapter)?;
            let w = load_weights(&weights, heads)?;
            let robot = the_robot()?;
            let run = avoid_everything::rollout::collect::CollectRun {
                robot: &robot,
                weights: &w,
                data: &data,
                out: &out,
                batch,
                max_states,
                seed,
                optimizer: optimizer.optimizer(),
            };
            rope_collect(&gpu, &run, cli.quiet)
        }
        Command::DepthCloud {
            depth,
            camera,
            q,
            points,
            seed,
            voxel,
            out,
        } => {
            use avoid_everything::perception::{camera::Calibration, depth, image::load_depth};
            let robot = the_robot()?;
            robot.real_limits.check(&q).context("--q")?;
            let calib = Calibration::load(&camera)?;
            let image = load_depth(&depth, &calib.intrinsics)?;
            let pixels = image.len();
            if points > pixels {
                anyhow::bail!(
                    "--points {points} is more than the frame's {pixels} pixels: a depth frame gives at most one point per pixel"
                );
            }
            let gpu = Gpu::new(cli.adapter)?;
            let how = match voxel {
                Some(v) => depth::Downsample::Voxel(v),
                None => depth::Downsample::Uniform,
            };
            let mut observer =
                depth::DepthObserver::new(&gpu, &robot, calib.intrinsics, points, how, seed)?;
            let frame = depth::CameraFrame {
                camera: calib.camera().pose,
                depth: &image,
                q: &q,
            };
            let cloud = observer.observe_at_most(&gpu, frame).with_context(|| {
                format!("{} after cropping and removing the robot", depth.display())
            })?;
            let flat: Vec<f32> = cloud.iter().flatten().copied().collect();
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                vec![cloud.len(), 3],
                bytemuck::cast_slice(&flat),
            )?;
            let meta = std::collections::HashMap::from([(
                "source".to_string(),
                depth.display().to_string(),
            )]);
            write_atomic(
                &out,
                &safetensors::serialize([("points", view)], Some(meta))?,
            )?;
            if cloud.len() < points {
                println!(
                    "wrote {} ({} points: all that are visible, fewer than --points {points}; none repeated)",
                    out.display(),
                    cloud.len()
                );
            } else {
                println!("wrote {} ({} points)", out.display(), cloud.len());
            }
            Ok(())
        }
        Command::InitWeights { out, small, seed } => {
            use rand::SeedableRng;
            let robot = the_robot()?;
            let config = if small {
                avoid_everything::demo::small_model(&robot).0
            } else {
                avoid_everything::model::config::MpiFormerConfig {
                    dof: robot.dof(),
                    ..Default::default()
                }
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let w = MpiFormerWeights::random(config, &mut rng)?;
            write_atomic(&out, &w.to_safetensors()?)?;
            println!("wrote {} (untrained, seed {seed})", out.display());
            Ok(())
        }
        Command::Selftest {
            paper,
            batch,
            tolerance,
            parity_only,
            fixture,
            out,
        } => {
            // The host runs the twins themselves: auto means a GPU, else lavapipe.
            let gpu = match cli.adapter {
                AdapterChoice::Auto => {
                    Gpu::new(AdapterChoice::Gpu).or_else(|_| Gpu::new(AdapterChoice::Software))?
                }
                choice => Gpu::new(choice)?,
            };
            let bar = progress::spinner(cli.quiet);
            let report = avoid_everything::selftest::run(
                &gpu,
                &avoid_everything::selftest::SelftestOptions {
                    paper,
                    batch,
                    tolerance,
                    fixtures: fixture,
                    twin_workloads: !parity_only,
                },
                &mut |m| bar.set_message(m.to_string()),
            )?;
            bar.finish_and_clear();
            let text = report.to_string();
            print!("{text}");
            if let Some(path) = out {
                write_atomic(&path, text.as_bytes())?;
            }
            if report.passed() {
                Ok(())
            } else {
                anyhow::bail!(
                    "selftest: {} failures on {}",
                    report.failures(),
                    report.adapter
                )
            }
        }
        Command::Demo {
            per_env,
            weights,
            untrained,
            model,
            out,
            no_pictures,
        } => {
            use avoid_everything::demo::DemoPolicy;
            let policy = match (weights, untrained) {
                (Some(path), _) => DemoPolicy::Weights(path),
                (None, true) => DemoPolicy::Untrained(model),
                (None, false) => DemoPolicy::Default,
            };
            let gpu = Gpu::new(cli.adapter)?;
            let bar = progress::spinner(cli.quiet);
            let report = avoid_everything::demo::run(
                &gpu,
                &avoid_everything::demo::DemoOptions {
                    per_env,
                    policy,
                    out,
                    pictures: !no_pictures,
                    robot: cli.robot.clone(),
                },
                &mut |m| bar.set_message(m),
            )?;
            bar.finish_and_clear();
            print!("{}", report.text());
            Ok(())
        }
        Command::Scene {
            env,
            seed,
            count,
            out,
            ik_retries,
            no_pictures,
            depth,
        } => {
            scene(env, seed, count, &out, ik_retries, !no_pictures, cli.quiet)?;
            if depth {
                let gpu = Gpu::new(cli.adapter)?;
                let robot = the_robot()?;
                let set = ProblemSet::load(&out.join("problems.json"), robot.dof())?;
                for p in avoid_everything::perception::pictures::depth_pictures(
                    &gpu,
                    &robot,
                    &set.problems,
                    seed,
                    &out,
                )? {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Gen(args) => gen(args, cli.quiet),
        Command::Rope(args) => rope(args, cli.adapter, cli.quiet),
        Command::Dagger(args) => dagger(args, cli.adapter, cli.quiet),
        Command::Train {
            config,
            settings,
            resume,
        } => {
            use avoid_everything::train::{config::TrainSettings, run};
            let gpu = Gpu::new(cli.adapter)?;
            let robot = the_robot()?;
            let file = match &config {
                Some(path) => TrainSettings::load(path)?,
                None => TrainSettings::default(),
            };
            let opts = settings.or(file).resolve(resume)?;
            let steps = opts.steps;
            // Ctrl-C: finish the step, write a checkpoint, stop.
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed))
                .context("installing the Ctrl-C handler")?;
            let bar = progress::bar(cli.quiet, steps as usize);
            let summary = run::train(&gpu, &robot, &opts, &stop, |step, terms| {
                progress::advance_to(&bar, step);
                bar.set_message(format!("loss {:.4}", terms.total));
            })?;
            bar.finish_and_clear();
            if summary.steps_run == 0 {
                println!(
                    "{} is already at step {} of --steps {}: nothing to train (raise --steps to go on)",
                    opts.out.display(),
                    summary.steps,
                    opts.steps
                );
            } else {
                println!(
                    "{} steps{}{}: last loss {:.5} (point match {:.5}, collision {:.5}); {:.2} samples/s; weights in {}",
                    summary.steps,
                    summary.resumed_at.map_or(String::new(), |s| format!(" (resumed at {s})")),
                    if summary.interrupted { " (interrupted; checkpoint written)" } else { "" },
                    summary.last.total,
                    summary.last.point_match,
                    summary.last.collision,
                    summary.samples_per_s,
                    summary.weights.display()
                );
            }
            print_validations(&summary.validations, "step");
            if !opts.settings.then.is_empty() && !summary.interrupted {
                println!(
                    "the recipe's next stages (from the repository root):\n  {}",
                    opts.settings.then.join("\n  ")
                );
            }
            Ok(())
        }
        Command::Bench { which } => {
            cli::bench::run(which, cli.adapter, cli.robot.as_deref(), cli.quiet)
        }
    }
}

fn robot(which: RobotCommand) -> Result<()> {
    match which {
        RobotCommand::Fk { q, spheres } => {
            let robot = the_robot()?;
            let q = q.unwrap_or_else(|| robot.neutral.clone());
            let report = avoid_everything::robot::report::fk_report(&robot, &q, spheres)?;
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        RobotCommand::Points { out, seed } => {
            // Built without the shipped point file, so a broken one can be replaced.
            let robot = Robot::from_files(RobotFiles {
                points: None,
                ..RobotFiles::panda()
            })?;
            let sets = robot.sample_point_sets(seed)?;
            write_atomic(&out, &sets.to_safetensors()?)?;
            println!(
                "wrote {} ({} robot, {} loss-source, {} gripper points; {})",
                out.display(),
                sets.robot.len(),
                sets.loss_source.len(),
                sets.gripper.len(),
                sets.source
            );
        }
        RobotCommand::Spheres {
            urdf,
            out,
            max_error,
        } => cli::robot::spheres(&urdf, &out, max_error)?,
    }
    Ok(())
}

fn scene(
    env: EnvKind,
    seed: u64,
    count: usize,
    out: &std::path::Path,
    ik_retries: usize,
    pictures: bool,
    quiet: bool,
) -> Result<()> {
    let robot = the_robot()?;
    let opts = EnvOptions {
        ik_retries,
        ..EnvOptions::default()
    };
    let bar = progress::bar(quiet, count);
    bar.set_message(format!("{env} problems"));
    let problems =
        avoid_everything::scene::env::generate_set(&robot, env, seed, count, &opts, &|| {
            bar.inc(1)
        })?;
    bar.finish_and_clear();
    let set = ProblemSet::new(problems);
    let path = out.join("problems.json");
    set.save(&path)?;
    println!(
        "wrote {} ({count} {env} problems, seed {seed})",
        path.display()
    );
    if pictures {
        for (i, p) in set.problems.iter().enumerate() {
            let img = avoid_everything::render::problem_picture(&robot, p, 640, 480)?;
            let png = out.join(format!("problem_{i:04}.png"));
            avoid_everything::render::save_png(&img, &png)?;
            println!("wrote {}", png.display());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn eval(
    gpu: &Gpu,
    w: &ModelWeights,
    weights: &std::path::Path,
    problems: &std::path::Path,
    (batch, out): (usize, &std::path::Path),
    observation_seed: u64,
    observation: Observation,
    quiet: bool,
) -> Result<()> {
    use avoid_everything::eval::run::{run, EvalRun};
    let bar = progress::bar(quiet, 1);
    let robot = the_robot()?;
    let (tables, _) = run(
        gpu,
        &EvalRun {
            robot: &robot,
            weights: w,
            weights_path: weights,
            problems,
            batch,
            out,
            observation_seed,
            depth: observation == Observation::Depth,
        },
        &mut |what, done, total| {
            bar.set_message(what.to_string());
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )
    .with_context(|| format!("evaluating {} on {}", weights.display(), problems.display()))?;
    bar.finish_and_clear();
    for t in &tables {
        print!("{}", t.markdown);
    }
    if !quiet {
        eprintln!("wrote {}/eval.md, eval*.json, problems*.csv", out.display());
    }
    Ok(())
}

fn rope_collect(
    gpu: &Gpu,
    run: &avoid_everything::rollout::collect::CollectRun,
    quiet: bool,
) -> Result<()> {
    use avoid_everything::rollout::collect::collect_file;
    let bar = progress::bar(quiet, 1);
    let (examples, stats) = collect_file(gpu, run, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .with_context(|| format!("collecting corrections from {}", run.data.display()))?;
    bar.finish_and_clear();
    println!("| count | value |\n|---|---:|");
    for (k, v) in serde_json::to_value(&stats)?.as_object().expect("a struct") {
        println!("| {k} | {v} |");
    }
    println!(
        "wrote {} ({examples} corrected examples)",
        run.out.display()
    );
    Ok(())
}

/// Either model's weights from a file, with the path in any error.
fn load_weights(path: &std::path::Path, heads: Option<usize>) -> Result<ModelWeights> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    ModelWeights::from_safetensors(&bytes, heads)
        .with_context(|| format!("loading {}", path.display()))
}

fn gen(args: GenArgs, quiet: bool) -> Result<()> {
    use avoid_everything::plan::gen;
    let robot = the_robot()?;
    match args.action {
        Some(GenAction::Merge { out, inputs }) => {
            let n = gen::split::merge(&robot, &inputs, &out)?;
            println!(
                "{n} problems from {} files → {}",
                inputs.len(),
                out.display()
            );
            return Ok(());
        }
        Some(GenAction::Split {
            input,
            out,
            val,
            test,
            seed,
        }) => {
            let s = gen::split::split(&robot, &input, &out, val, test, seed)?;
            println!(
                "{} scenes: train {} / val {} / test {} problems (mini_train {}), in {}",
                s.scenes,
                s.train,
                s.val,
                s.test,
                s.mini_train,
                out.display()
            );
            return Ok(());
        }
        None => {}
    }
    let mut opts = gen::GenOptions::new(args.env, args.scenes, args.seed);
    opts.neutral = args.neutral;
    opts.shard = args.shard;
    opts.set_size = args.set_size;
    opts.buffer = args.buffer;
    opts.env_options.ik_retries = args.ik_retries;
    opts.expert.planner = args.planner;
    opts.expert.rrt_star.max_iterations = args.plan_iterations;
    opts.expert.smooth.timing = args.timing;
    opts.expert.smooth_attempts = args.smooth_attempts;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(j) = args.jobs {
        pool = pool.num_threads(j.max(1));
    }
    let pool = pool.build().context("starting the worker threads")?;
    let bar = progress::bar(quiet, 0);
    bar.set_message("scenes");
    let summary = pool.install(|| {
        gen::run(&robot, &opts, &args.out, &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
    })?;
    bar.finish_and_clear();
    println!("{summary}");
    Ok(())
}

fn info(choice: AdapterChoice, json: bool) -> Result<()> {
    let gpu = Gpu::new(choice).with_context(|| format!("opening the {choice} adapter"))?;
    let info = GpuInfo::of(&gpu);
    if json {
        println!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(());
    }
    println!("Chosen with --adapter {choice}:\n");
    print!("{info}");
    println!("\nAll devices on this machine:");
    println!("- {} (--adapter cpu)", Gpu::host().adapter_info().name);
    for line in list_adapters() {
        println!("- {line}");
    }
    Ok(())
}
