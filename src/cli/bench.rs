//! `avoid bench …`: the benchmarks' flags and one runner per benchmark:
//! each opens its device, runs the library's benchmark with a progress line,
//! prints its table and writes its JSON (`print_and_save`).

use std::path::PathBuf;

use anyhow::Result;
use avoid_everything::bench;
use avoid_everything::fsutil::write_atomic;
use avoid_everything::gpu::{AdapterChoice, Gpu};
use avoid_everything::progress;
use avoid_everything::robot::Robot;
use clap::Subcommand;

/// The peak rates the per-dispatch breakdown's achieved fractions are of:
/// a datasheet's figures, or (both flags absent) measured on the device.
#[derive(clap::Args)]
pub struct PeakArgs {
    /// Peak GFLOP/s of the device (both --peak-* or neither).
    #[arg(long, requires = "peak_gbs", value_parser = avoid_everything::args::positive)]
    peak_gflops: Option<f64>,
    /// Peak memory bandwidth, GB/s.
    #[arg(long, requires = "peak_gflops", value_parser = avoid_everything::args::positive)]
    peak_gbs: Option<f64>,
}

impl PeakArgs {
    fn given(&self) -> Option<avoid_everything::gpu::Peaks> {
        bench::peaks::given(self.peak_gflops, self.peak_gbs)
    }
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Policy step latency (p50/p99) and throughput for the full MπFormer, with a per-op breakdown.
    Policy {
        #[arg(long, default_value_t = 10, value_parser = avoid_everything::args::count)]
        reps: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,16,64", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        /// Use the small test configuration instead of the paper's.
        #[arg(long)]
        small: bool,
        #[command(flatten)]
        peaks: PeakArgs,
        #[arg(long, default_value = "bench-out/policy.json")]
        json: PathBuf,
    },
    /// MπFormer and MπNets side by side: Hz at batch 1, throughput, memory, per-op times.
    Hz {
        #[arg(long, default_value_t = 20, value_parser = avoid_everything::args::count)]
        reps: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,16,64,256", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        /// Small models instead of the paper's.
        #[arg(long)]
        small: bool,
        /// Also time PyTorch on this CPU in the same run: the vectorised
        /// forwards of this script (needs python3 with torch and numpy).
        #[arg(long, num_args = 0..=1, default_missing_value = "tools/reference/bench_torch.py")]
        torch: Option<PathBuf>,
        #[command(flatten)]
        peaks: PeakArgs,
        #[arg(long, default_value = "bench-out/hz.json")]
        json: PathBuf,
    },
    /// Each planner + the full post-processing on fixed cubby and tabletop problems: success, time, checks/s.
    Plan {
        /// Problems per environment.
        #[arg(long, default_value_t = 20, value_parser = avoid_everything::args::count)]
        problems: usize,
        #[arg(long, value_delimiter = ',', default_value = "rrt-connect,rrt-star")]
        planners: Vec<avoid_everything::plan::expert::Planner>,
        /// Scenes per environment run through `avoid gen` (0: skip).
        #[arg(long, default_value_t = 2)]
        gen_scenes: u64,
        #[arg(long, default_value = "bench-out/plan.json")]
        json: PathBuf,
    },
    /// Training samples per second (clouds, forward, loss, backward, AdamW) and GPU memory.
    Train {
        #[arg(long, value_delimiter = ',', default_value = "2,10", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        /// Timed steps per row (after one warm-up step).
        #[arg(long, default_value_t = 2, value_parser = avoid_everything::args::count)]
        steps: usize,
        /// Also the paper's model (slow on a software adapter).
        #[arg(long)]
        full: bool,
        /// Also MπNets (small; with --full also the paper's).
        #[arg(long)]
        mpinets: bool,
        /// Also one PyTorch training step of each model on this CPU (this script).
        #[arg(long, num_args = 0..=1, default_missing_value = "tools/reference/bench_torch.py")]
        torch: Option<PathBuf>,
        /// Also time one step of the first row per dispatch label.
        #[arg(long)]
        profile: bool,
        /// Also this second device (e.g. `software` beside `--adapter cpu`),
        /// its steps interleaved with the main device's, one after the other.
        #[arg(long)]
        against: Option<AdapterChoice>,
        #[arg(long, default_value = "bench-out/train.json")]
        json: PathBuf,
    },
    /// Depth pipeline time per frame: render, back-projection, masking, downsampling.
    Perception {
        #[arg(long, default_value_t = 10, value_parser = avoid_everything::args::count)]
        reps: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,8", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        #[arg(long, default_value = "bench-out/perception.json")]
        json: PathBuf,
    },
    /// Policy steps per second in batched rollouts, and ROPE corrections per second.
    Rollout {
        #[arg(long, value_delimiter = ',', default_value = "1,16,64,256", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        /// Policy steps per timed rollout.
        #[arg(long, default_value_t = 3, value_parser = avoid_everything::args::count)]
        steps: usize,
        /// The demo's small model instead of the paper's.
        #[arg(long)]
        small: bool,
        /// Configurations corrected jointly, per row.
        #[arg(long, value_delimiter = ',', default_value = "1,8,32", value_parser = avoid_everything::args::count)]
        corrections: Vec<usize>,
        #[arg(long, default_value = "bench-out/rollout.json")]
        json: PathBuf,
    },
    /// Batched FK + spheres + robot points (B = 1, 1024, 16384) and collision checks per second.
    Kinematics {
        #[arg(long, default_value_t = 5, value_parser = avoid_everything::args::count)]
        reps: usize,
        /// Batch sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,1024,16384", value_parser = avoid_everything::args::count)]
        batches: Vec<usize>,
        #[arg(long, default_value = "bench-out/kinematics.json")]
        json: PathBuf,
    },
    /// GFLOP/s of the GEMM kernels at MπFormer's shapes, beside a CPU GEMM.
    Gemm {
        /// Timed runs per shape (after one warm-up).
        #[arg(long, default_value_t = 5, value_parser = avoid_everything::args::count)]
        reps: usize,
        /// Three shapes instead of all eleven.
        #[arg(long)]
        quick: bool,
        /// Where to write the JSON report.
        #[arg(long, default_value = "bench-out/gemm.json")]
        json: PathBuf,
    },
    /// Every file loader fed seeded corruptions of valid inputs, until the
    /// time is out: cases tried, refused, failures (a panic, or a non-finite
    /// number accepted); failing inputs are saved beside the JSON. Exits
    /// non-zero on any failure.
    Fuzz {
        #[arg(long, default_value_t = 1.0, value_parser = avoid_everything::args::positive)]
        minutes: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "bench-out/fuzz.json")]
        json: PathBuf,
    },
    /// The control loop held for minutes at a fixed rate on a changing
    /// observation: latency p50/p99/p99.9/max, missed deadlines, memory growth.
    Soak {
        #[arg(long, default_value_t = 1.0, value_parser = avoid_everything::args::positive)]
        minutes: f64,
        /// Steps per second [default: half the rate a warm-up sustains].
        #[arg(long, value_parser = avoid_everything::args::positive)]
        hz: Option<f64>,
        /// Weights to step [default: the shipped default model].
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long, default_value = "bench-out/soak.json")]
        json: PathBuf,
    },
    /// An ESTIMATE of a batch-1 step of both paper models on a GPU not at
    /// hand, from a cost model of their recorded dispatches (roofline of
    /// FLOPs and bound bytes, a launch cost, FPS's dependent iterations);
    /// the defaults are an H100 SXM's datasheet peaks and assumed costs.
    Estimate {
        #[arg(long, default_value_t = 67_000.0, value_parser = avoid_everything::args::positive)]
        peak_gflops: f64,
        #[arg(long, default_value_t = 3_350.0, value_parser = avoid_everything::args::positive)]
        bandwidth_gbs: f64,
        #[arg(long, default_value_t = 3.0, value_parser = avoid_everything::args::non_negative)]
        launch_us: f64,
        #[arg(long, default_value_t = 0.25, value_parser = avoid_everything::args::non_negative)]
        iteration_us: f64,
        /// The share of both peaks the kernels reach (1: the roofline).
        #[arg(long, default_value_t = 0.25, value_parser = avoid_everything::args::share)]
        efficiency: f64,
        /// Streaming multiprocessors: smaller grids reach that share of the peaks only.
        #[arg(long, default_value_t = 132, value_parser = avoid_everything::args::count)]
        sms: usize,
        /// The device's name in the report [default: the H100 figures' description].
        #[arg(long)]
        device: Option<String>,
        #[arg(long, default_value = "bench-out/estimate.json")]
        json: PathBuf,
    },
}

impl BenchCommand {
    /// Where the report's JSON goes.
    pub fn json(&self) -> &std::path::Path {
        match self {
            BenchCommand::Policy { json, .. }
            | BenchCommand::Hz { json, .. }
            | BenchCommand::Plan { json, .. }
            | BenchCommand::Train { json, .. }
            | BenchCommand::Perception { json, .. }
            | BenchCommand::Rollout { json, .. }
            | BenchCommand::Kinematics { json, .. }
            | BenchCommand::Gemm { json, .. }
            | BenchCommand::Fuzz { json, .. }
            | BenchCommand::Soak { json, .. }
            | BenchCommand::Estimate { json, .. } => json,
        }
    }
}

/// A benchmark's progress callback: each call names the next stage and
/// moves the bar on by one.
fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(&str) + '_ {
    move |m| {
        bar.set_message(m.to_string());
        bar.inc(1);
    }
}

/// Runs one benchmark on `adapter`.
/// `robot`: `--robot` (the Panda when `None`), for the benches that take one.
pub fn run(
    which: BenchCommand,
    adapter: AdapterChoice,
    robot: Option<&std::path::Path>,
    quiet: bool,
) -> Result<()> {
    match which {
        BenchCommand::Policy {
            reps,
            batches,
            small,
            peaks,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let bar = progress::bar(quiet, batches.len());
            let config = if small {
                avoid_everything::model::config::MpiFormerConfig::small_on_robot()
            } else {
                Default::default()
            };
            let report = bench::policy::run(
                &gpu,
                &bench::policy::Options {
                    reps,
                    batches,
                    config,
                    peaks: peaks.given(),
                },
                advance(&bar),
            )?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Hz {
            reps,
            batches,
            small,
            torch,
            peaks,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let bar = progress::bar(quiet, 2 * batches.len() + 2);
            let mut opts = if small {
                bench::hz::Options::small(reps, batches)
            } else {
                bench::hz::Options::paper(reps, batches)
            };
            opts.torch_script = torch;
            opts.peaks = peaks.given();
            let report = bench::hz::run(&gpu, &opts, advance(&bar))?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Plan {
            problems,
            planners,
            gen_scenes,
            json,
        } => {
            let bar = progress::spinner(quiet);
            let robot = avoid_everything::robot::Robot::load(robot)?;
            let report = bench::plan::run(&robot, problems, &planners, gen_scenes, |m| {
                bar.set_message(m.to_string())
            })?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Train {
            batches,
            steps,
            full,
            mpinets,
            torch,
            profile,
            against,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let against = against.map(Gpu::new).transpose()?;
            let models = bench::train::models(full, mpinets)?;
            let bar = progress::spinner(quiet);
            let report = bench::train::run(
                &gpu,
                against.as_ref(),
                &models,
                &batches,
                steps,
                torch.as_deref(),
                profile,
                |m| bar.set_message(m.to_string()),
            )?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Perception {
            reps,
            batches,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let bar = progress::bar(quiet, batches.len());
            let report = bench::perception::run(&gpu, reps, &batches, advance(&bar))?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Rollout {
            batches,
            steps,
            small,
            corrections,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let full = Robot::panda()?;
            let (config, robot) = if small {
                avoid_everything::demo::small_model(&full)
            } else {
                (Default::default(), full)
            };
            let bar = progress::bar(quiet, batches.len() + corrections.len());
            let report = bench::rollout::run(
                &gpu,
                &bench::rollout::Options {
                    batches,
                    steps,
                    config,
                    robot,
                    correction_sizes: corrections,
                },
                advance(&bar),
            )?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Kinematics {
            reps,
            batches,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let bar = progress::bar(quiet, 2 * batches.len());
            let robot = avoid_everything::robot::Robot::load(robot)?;
            let report = bench::kinematics::run(
                &gpu,
                &robot,
                &bench::kinematics::Options { reps, batches },
                advance(&bar),
            )?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Gemm { reps, quick, json } => {
            let gpu = Gpu::new(adapter)?;
            let opts = bench::gemm::Options {
                reps,
                shapes: if quick {
                    bench::gemm::QUICK
                } else {
                    bench::gemm::MPIFORMER
                },
            };
            let bar = progress::bar(quiet, opts.shapes.len());
            let report = bench::gemm::run(&gpu, &opts, |s| {
                bar.set_message(s.what);
                bar.inc(1);
            })?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Estimate {
            peak_gflops,
            bandwidth_gbs,
            launch_us,
            iteration_us,
            efficiency,
            sms,
            device,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let h100 = bench::estimate::DeviceFigures::h100();
            let figures = bench::estimate::DeviceFigures {
                name: device.unwrap_or(h100.name),
                peak_gflops,
                bandwidth_gbs,
                launch_us,
                iteration_us,
                efficiency,
                sms: sms as u32,
            };
            let report = bench::estimate::run(&gpu, &figures)?;
            print_and_save(&report, &json, quiet)
        }
        BenchCommand::Fuzz {
            minutes,
            seed,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let targets = bench::fuzz::targets(&gpu)?;
            let duration = std::time::Duration::from_secs_f64(60.0 * minutes);
            if !quiet {
                eprintln!("fuzzing {} loaders for {minutes} min", targets.len());
            }
            let start = std::time::Instant::now();
            let reports = bench::fuzz::run(&targets, 0, Some(duration), seed);
            let report = bench::fuzz::FuzzReport {
                adapter: gpu.adapter_info().name,
                seed,
                seconds: start.elapsed().as_secs_f64(),
                targets: reports,
            };
            let dir = json.with_file_name("fuzz-failures");
            for r in &report.targets {
                for (i, input) in r.inputs.iter().enumerate() {
                    let name: String = r
                        .name
                        .chars()
                        .map(|c| if c.is_alphanumeric() { c } else { '_' })
                        .collect();
                    write_atomic(&dir.join(format!("{name}-{i}.bin")), input)?;
                }
            }
            print_and_save(&report, &json, quiet)?;
            if report.failures() > 0 {
                anyhow::bail!(
                    "{} fuzz cases failed; their inputs are in {}",
                    report.failures(),
                    dir.display()
                );
            }
            Ok(())
        }
        BenchCommand::Soak {
            minutes,
            hz,
            weights,
            json,
        } => {
            let gpu = Gpu::new(adapter)?;
            let (w, model) = match &weights {
                Some(path) => (crate::load_weights(path, None)?, path.display().to_string()),
                None => (
                    avoid_everything::demo::default_weights()?,
                    "the default model".to_string(),
                ),
            };
            let opts = bench::soak::Options {
                duration: std::time::Duration::from_secs_f64(60.0 * minutes),
                hz,
                steps_per_problem: 70,
            };
            let bar = progress::bar(quiet, (60.0 * minutes) as usize);
            bar.set_message("seconds");
            let report = bench::soak::run(&gpu, &w, &model, &opts, |s| bar.set_position(s as u64))?;
            bar.finish_and_clear();
            print_and_save(&report, &json, quiet)
        }
    }
}

/// Prints a benchmark's table and writes its JSON.
fn print_and_save(
    report: &(impl std::fmt::Display + serde::Serialize),
    json: &std::path::Path,
    quiet: bool,
) -> Result<()> {
    print!("{report}");
    write_atomic(json, serde_json::to_string_pretty(report)?.as_bytes())?;
    if !quiet {
        eprintln!("wrote {}", json.display());
    }
    Ok(())
}
