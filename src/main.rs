//! `sport-viz`: the command line. Argument parsing and error reporting only; the work is in the
//! library.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use sport_viz::sampler::GoalSampler;
use sport_viz::{assets, bench, datagen, eval, model, pipeline, scene, sim, viz};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Debug language-conditioned object placements (SPORT): run a placement on a scene and write a
/// Rerun recording of every stage.
#[derive(Parser)]
#[command(
    name = "sport-viz",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Args)]
struct RunArgs {
    /// Scene file (.mcap) to run on.
    #[arg(required = true)]
    scene: Option<PathBuf>,
    /// The instruction, e.g. "put the red mug to the left of the bowl". Without it, the scene's
    /// stored instruction number --instruction is used.
    #[arg(long = "cmd")]
    cmd: Option<String>,
    /// Which of the scene's stored instructions to run when --cmd is not given.
    #[arg(long, default_value_t = 0)]
    instruction: usize,
    /// Where to save the recording (default: recordings/<scene>-<instruction>.rrd).
    #[arg(long)]
    save: Option<PathBuf>,
    /// Stream to a running Rerun viewer (optionally at this gRPC URL) instead of saving;
    /// with --save, do both.
    #[arg(long, num_args = 0..=1, default_missing_value = "")]
    connect: Option<String>,
    #[command(flatten)]
    sampler: SamplerArgs,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Step the diffusion sampler from the terminal (n: next step, c: continue, t N: run to
    /// step N, s SEED: resample with another seed, p: print the pose), streaming to the viewer
    /// (saving a .rrd instead when none is running).
    #[arg(long)]
    interactive: bool,
    /// For a ROS 2 bag: the colour image topic (default: detected from driver names).
    #[arg(long)]
    color_topic: Option<String>,
    /// For a ROS 2 bag: the registered depth topic.
    #[arg(long)]
    depth_topic: Option<String>,
    /// For a ROS 2 bag: the colour camera_info topic.
    #[arg(long)]
    info_topic: Option<String>,
    /// For a ROS 2 bag: use the frame nearest to this many seconds after the bag's start
    /// (default: the first colour frame).
    #[arg(long)]
    at: Option<f64>,
    /// For a ROS 2 bag: fuse this many registered depth frames around --at (per-pixel median of
    /// the valid ones) before import: noise and holes drop. The camera must not move meanwhile.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=255))]
    frames: u64,
}

#[derive(Args, Clone)]
struct SamplerArgs {
    /// Goal-pose sampler.
    #[arg(long, value_enum, default_value_t = SamplerArg::Diffusion)]
    sampler: SamplerArg,
    /// Model folder (encoder.onnx, denoiser.onnx) for the diffusion sampler (default: the
    /// committed models/sport-minilm).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Diffusion samples drawn per placement, in one batch (see --select).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Denoising steps: the model's T (200) runs DDPM, the paper's sampler; fewer runs the fast
    /// --solver (deterministic) on the same model, about T/N times faster per sample.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    steps: Option<u64>,
    /// Solver for --steps below the model's T: `ddim` (evenly strided timesteps) or
    /// `dpm-solver` (DPM-Solver++ 2M, second order, on a log-SNR grid; one network call per step
    /// like DDIM).
    #[arg(long, value_enum, default_value_t = SolverArg::Ddim)]
    solver: SolverArg,
    /// Which of the K samples is used: the least penetrating (`penetration`), the first that
    /// passes the rapier realism check (`physics`), or the first that is realistic and whose
    /// parsed relation holds (`full`: uses the relation's geometry, which the model should learn).
    #[arg(long, value_enum, default_value_t = SelectArg::Penetration)]
    select: SelectArg,
    /// Physics guidance scale: in the late denoising steps each sample's predicted pose is
    /// pushed out of the table and the other objects (1 = resolve each contact fully; 0 = off,
    /// the paper). Default: the model's `sport.guidance` metadata, else 0.
    #[arg(long, allow_negative_numbers = true)]
    guidance: Option<f32>,
    /// What the diffusion model reads: `parsed` (the parse in the canonical training wording, so
    /// any wording the parser understands conditions the model alike) or `raw` (the command as
    /// written, the paper's setting).
    #[arg(long, value_enum, default_value_t = TextArg::Parsed)]
    text: TextArg,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TextArg {
    Parsed,
    Raw,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SolverArg {
    Ddim,
    DpmSolver,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SelectArg {
    Penetration,
    Physics,
    Full,
}

impl SamplerArgs {
    fn kind(&self) -> pipeline::SamplerKind {
        match self.sampler {
            SamplerArg::Diffusion => pipeline::SamplerKind::Diffusion,
            SamplerArg::Region => pipeline::SamplerKind::Region,
            SamplerArg::Random => pipeline::SamplerKind::Random,
        }
    }
    fn model_dir(&self) -> PathBuf {
        self.model
            .clone()
            .unwrap_or_else(model::sport::default_model_dir)
    }
    fn diffusion(&self) -> sport_viz::sampler::diffusion::DiffusionOptions {
        use sport_viz::sampler::diffusion::{DiffusionOptions, Selection, Solver, TextInput};
        DiffusionOptions {
            samples: self.samples as usize,
            steps: self.steps.map(|n| n as usize),
            solver: match self.solver {
                SolverArg::Ddim => Solver::Ddim,
                SolverArg::DpmSolver => Solver::DpmSolver,
            },
            select: match self.select {
                SelectArg::Penetration => Selection::Penetration,
                SelectArg::Physics => Selection::Physics,
                SelectArg::Full => Selection::Full,
            },
            guidance: self.guidance,
            text: match self.text {
                TextArg::Parsed => TextInput::Parsed,
                TextArg::Raw => TextInput::Raw,
            },
            ..DiffusionOptions::default()
        }
    }
    fn build(&self, seed: u64) -> Result<Box<dyn GoalSampler>> {
        Ok(self
            .kind()
            .build(&self.model_dir(), self.diffusion(), seed)?)
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SamplerArg {
    /// The learned SPORT model: DDPM over the movable object's pose (ONNX graphs).
    Diffusion,
    /// Baseline: sample inside the relation's region, reject collisions.
    Region,
    /// Baseline: a random pose on the table.
    Random,
}

#[derive(Subcommand)]
enum Command {
    /// Create or inspect scene files.
    #[command(subcommand)]
    Scene(SceneCommand),
    /// Generate a dataset of physically valid placements with instructions (safetensors shards).
    Gen {
        #[arg(long, value_enum, default_value_t = SplitArg::Train)]
        split: SplitArg,
        /// Total instances of the dataset (all machines together).
        #[arg(long)]
        instances: u64,
        /// Output folder (shards resume: complete ones are kept).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Make only the shards k, k+n, k+2n, ... (one of n machines), e.g. 3/8.
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Instances per shard file.
        #[arg(long, default_value_t = 500)]
        per_shard: usize,
        /// Phrasings: the training ones, or only those held out of training.
        #[arg(long, value_enum, default_value_t = PhrasingArg::Train)]
        phrasing: PhrasingArg,
        /// Points per object cloud.
        #[arg(long, default_value_t = 256)]
        points: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Look at a generated dataset.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Measure pose accuracy, physical realism and overall success on unseen objects (Table 1).
    Eval {
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Phrasings of the instructions: those seen in training, or only held-out ones.
        #[arg(long, value_enum, default_value_t = PhrasingArg::Train)]
        phrasing: PhrasingArg,
        #[arg(long, default_value_t = 200)]
        instances: u64,
        #[command(flatten)]
        sampler: SamplerArgs,
        /// Seed of the evaluation instances.
        #[arg(long, default_value_t = eval::EVAL_SEED)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the full report (every instance) as JSON instead of the table.
        #[arg(long)]
        json: bool,
        /// Write one recording per failure into this folder, named by failure kind, plus
        /// `triage.rrd` (every failure on one `instance` timeline), `index.html` (counts and
        /// top-down thumbnails) and `summary.md`.
        #[arg(long)]
        triage: Option<PathBuf>,
        /// With --triage: every instance is a case of triage.rrd and index.html, not only the
        /// failures.
        #[arg(long, requires = "triage")]
        triage_all: bool,
        /// Evaluate a second model (folder) on the same instances and seeds, list the instances
        /// where the two differ, and (with --triage DIR) write `DIR/compare-NNNNN.rrd` for each:
        /// this model's run with the other model's goal beside it.
        #[arg(long)]
        compare_model: Option<PathBuf>,
        /// Object masks: the simulator's (the paper's SPORT*), or our own segmentation of the
        /// noisy rendering, each segment named after the object it overlaps most.
        #[arg(long, value_enum, default_value_t = MasksArg::Truth)]
        masks: MasksArg,
        /// Only instances whose movable and reference objects are of categories training never
        /// saw.
        #[arg(long, value_enum, default_value_t = CategoriesArg::All)]
        categories: CategoriesArg,
        /// Diagnostic oracle: physics guidance and selection see the simulator's true shapes
        /// instead of the observed clouds' hulls (to measure what that was worth; never a
        /// result).
        #[arg(long)]
        oracle_geometry: bool,
        /// Diagnostic oracle: the instance's truth instead of the parse.
        #[arg(long)]
        oracle_parse: bool,
        /// Diagnostic oracle: the sampler knows each object by the simulator's pose (its frame
        /// and rotation) instead of the middle of its cloud's footprint on the table.
        #[arg(long)]
        oracle_frames: bool,
        /// Also write the full report (JSON, with the command) to this file, atomically.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Regenerate Table 1 in README.md and the model card from the committed reports
    /// (reports/table1/table.json lists the rows); --check only compares.
    Table1 {
        /// Fail (exit 1) when README.md or the model card differs from the reports.
        #[arg(long)]
        check: bool,
        /// The repository root.
        #[arg(long, default_value = ".")]
        root: PathBuf,
    },
    /// The object library.
    #[command(subcommand)]
    Objects(ObjectsCommand),
    /// Model folders (encoder.onnx, denoiser.onnx): check one against the interface.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Print render time and settle-check throughput.
    Bench {
        /// Scenes to prepare.
        #[arg(long, default_value_t = 8)]
        scenes: usize,
        /// Realism checks per pass.
        #[arg(long, default_value_t = 3000)]
        checks: usize,
        /// Threads of the parallel pass (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Also benchmark dataset generation on this many instances, with the same workload
        /// run in PyBullet side by side (needs pybullet in .venv).
        #[arg(long)]
        generation: Option<usize>,
        /// Only time the diffusion sampler (text encoder + scene encoder + every step) at batch
        /// 1 on one core, and its throughput at larger batches.
        #[arg(long)]
        diffusion: bool,
        /// Model folder for --diffusion (default: the committed models/sport-minilm).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Repeats per figure of --diffusion (the median is printed).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Only time a served model (`tcp://HOST:PORT`, e.g. training/sport_train/serve.py)
        /// against the ONNX folder of --model in the same run: per denoising step, the
        /// server's own compute and what the transport adds.
        #[arg(long)]
        served: Option<String>,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MasksArg {
    Truth,
    Segmented,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum CategoriesArg {
    All,
    Novel,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SplitArg {
    Train,
    Test,
}

impl From<SplitArg> for assets::Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Train => assets::Split::Train,
            SplitArg::Test => assets::Split::Test,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum PhrasingArg {
    Train,
    HeldOut,
}

#[derive(Subcommand)]
enum DatasetCommand {
    /// Write one generated instance as a scene file (then record it with `sport-viz FILE`).
    Show {
        /// Dataset folder.
        dir: PathBuf,
        #[arg(long)]
        instance: u64,
        /// Scene file to write.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Summarise a dataset folder: instances, relations, rejection rates.
    Stats { dir: PathBuf },
}

#[derive(Subcommand)]
enum ModelCommand {
    /// Check a model folder against the interface (docs/model-interface.md): every port,
    /// dimension and metadata key, then a placement with it on a generated scene. Lists every
    /// problem with what to do; exit status 1 if there is one. A served model (tcp://HOST:PORT)
    /// is checked by its greeting and the placement.
    Check {
        /// The model folder, or a model server's tcp:// URL.
        dir: PathBuf,
    },
}

#[derive(Subcommand)]
enum ObjectsCommand {
    /// List the objects with their sizes.
    List {
        #[arg(long, value_enum)]
        split: Option<SplitArg>,
    },
}

#[derive(Subcommand)]
enum SceneCommand {
    /// Generate a random simulated tabletop scene.
    New {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Number of objects (1-8).
        #[arg(long, default_value_t = 4)]
        objects: usize,
        #[arg(long, default_value_t = 320)]
        width: u32,
        #[arg(long, default_value_t = 240)]
        height: u32,
        /// Output file.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// List a scene's objects and instructions.
    Info { scene: PathBuf },
    /// Import a captured RGB-D frame: undistort, find the table and the objects, write a scene.
    /// Depth must be registered to the colour camera (same size and intrinsics).
    Import {
        /// Colour image (PNG or JPEG).
        #[arg(long)]
        color: PathBuf,
        /// Depth image: 16-bit PNG (units of --depth-scale metres) or a float .npy in metres.
        #[arg(long)]
        depth: PathBuf,
        /// Intrinsics: JSON (fx, fy, cx, cy, width, height, distortion_model, distortion) or a
        /// ROS camera_info YAML (plumb_bob / rational_polynomial).
        #[arg(long)]
        intrinsics: PathBuf,
        /// Metres per depth unit of a 16-bit depth PNG.
        #[arg(long, default_value_t = 0.001)]
        depth_scale: f32,
        /// Instance masks from an external segmenter (single-channel PNG of ids, 0 = none):
        /// objects are these instead of the geometric clusters.
        #[arg(long)]
        mask: Option<PathBuf>,
        /// Labels of the mask's ids (JSON object, e.g. {"1": "mug", "2": "plate"}).
        #[arg(long, requires = "mask")]
        labels: Option<PathBuf>,
        /// Output scene file (.mcap).
        #[arg(short, long)]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Die quietly on a closed pipe (`sport-viz ... | head`) like other Unix tools, instead of
    // panicking in println!; but not when streaming to a viewer: a viewer closed mid-stream
    // would kill the run by SIGPIPE on its socket before the saved recording is complete.
    let streams = cli.command.is_none() && (cli.run.connect.is_some() || cli.run.interactive);
    #[cfg(unix)]
    if !streams {
        // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    // Long runs stop at a safe point on Ctrl-C and say how to resume.
    if matches!(
        cli.command,
        Some(Command::Gen { .. } | Command::Eval { .. })
    ) {
        sport_viz::util::interrupt::install_ctrl_c();
    }
    match real_main(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            // 128 + SIGINT, as a shell reports a run stopped by Ctrl-C.
            if sport_viz::util::interrupt::interrupted() {
                return ExitCode::from(130);
            }
            ExitCode::from(1)
        }
    }
}

fn real_main(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Some(Command::Scene(SceneCommand::New {
            seed,
            objects,
            width,
            height,
            out,
        })) => {
            let cfg = sim::SceneConfig::default()
                .seed(seed)
                .object_count(objects)
                .image_size(width, height);
            let s = sim::generate(&cfg)?;
            scene::write_scene(&s, &out)?;
            println!(
                "wrote {} ({} objects, {} instructions)",
                out.display(),
                s.objects.len(),
                s.instructions.len()
            );
            print_info(&s);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Scene(SceneCommand::Import {
            color,
            depth,
            intrinsics,
            depth_scale,
            mask,
            labels,
            out,
        })) => {
            if !(depth_scale.is_finite() && depth_scale > 0.0) {
                bail!("--depth-scale must be a positive number of metres per unit");
            }
            let name = out
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "captured".into());
            let (s, report) = sport_viz::capture::import_with_masks(
                &color,
                &depth,
                &intrinsics,
                depth_scale,
                mask.as_deref().map(|m| (m, labels.as_deref())),
                &name,
            )?;
            scene::write_scene(&s, &out)?;
            println!(
                "wrote {}: table plane from {} of {} valid pixels, {} object(s)",
                out.display(),
                report.plane_inliers,
                report.valid_pixels,
                s.objects.len()
            );
            for c in &report.clusters {
                let p = c.centroid_world_m;
                println!(
                    "  cluster at ({:.3}, {:.3}, {:.3}) m, {} points: {} {}",
                    p.x,
                    p.y,
                    p.z,
                    c.points,
                    if c.kept { "kept," } else { "dropped:" },
                    c.reason
                );
            }
            print_info(&s);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Scene(SceneCommand::Info { scene: path })) => {
            print_info(&scene::read_scene(&path)?);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Table1 { check, root }) => {
            let paths = sport_viz::table1::update(&root, check)?;
            for p in paths {
                println!(
                    "{} {}",
                    if check { "checked" } else { "wrote" },
                    p.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Bench {
            scenes,
            checks,
            threads,
            generation,
            diffusion,
            model: model_dir,
            repeats,
            served,
        }) => {
            if let Some(url) = served {
                let dir = model_dir.unwrap_or_else(model::sport::default_model_dir);
                let report =
                    bench::served_overhead(&dir, &url, repeats).map_err(anyhow::Error::msg)?;
                print!("{report}");
                return Ok(ExitCode::SUCCESS);
            }
            if diffusion {
                let dir = model_dir.unwrap_or_else(model::sport::default_model_dir);
                let report = bench::diffusion_latency(&dir, repeats, &[8, 32, 128])
                    .map_err(anyhow::Error::msg)?;
                print!("{report}");
                return Ok(ExitCode::SUCCESS);
            }
            let threads = threads.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            if scenes == 0 || checks == 0 || threads == 0 {
                bail!("--scenes, --checks and --threads must be positive");
            }
            let report = bench::run(scenes, checks, threads).map_err(anyhow::Error::msg)?;
            println!("{report}");
            if let Some(n) = generation.filter(|&n| n > 0) {
                let root = std::env::current_dir()?;
                let (py, script) = (
                    root.join(".venv/bin/python"),
                    root.join("tests/py/pybullet_workload.py"),
                );
                let peer =
                    (py.exists() && script.exists()).then_some((py.as_path(), script.as_path()));
                if peer.is_none() {
                    eprintln!("note: no .venv/bin/python or tests/py/pybullet_workload.py here (run from the repository after `bash .ci/setup`): PyBullet peer skipped");
                }
                println!(
                    "{}",
                    bench::run_generation(n, peer).map_err(anyhow::Error::msg)?
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Gen {
            split,
            instances,
            out,
            seed,
            shard,
            per_shard,
            phrasing,
            points,
            threads,
        }) => {
            let part = datagen::parse_shard_spec(&shard)?;
            if instances == 0 || per_shard == 0 || points == 0 {
                bail!("--instances, --per-shard and --points must be positive");
            }
            let cfg = datagen::GenConfig {
                split: split.into(),
                phrasing: match phrasing {
                    PhrasingArg::Train => datagen::grammar::Phrasing::Train,
                    PhrasingArg::HeldOut => datagen::grammar::Phrasing::HeldOut,
                },
                seed,
                points_per_object: points,
                per_shard,
                ..Default::default()
            };
            let threads = threads.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            let pb = indicatif::ProgressBar::new(0);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} generating [{bar:40}] {pos}/{len} instances, {per_sec}, eta {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let summary = datagen::run(&cfg, instances, &out, part, threads, &pb)?;
            pb.finish_and_clear();
            println!(
                "{} shard(s) written, {} already complete; {} instances in {:.1} s ({:.2} valid instances/s/core on {threads} thread(s))",
                summary.shards_written,
                summary.shards_skipped,
                summary.instances_written,
                summary.seconds,
                summary.instances_written as f64 / summary.seconds.max(1e-9) / threads as f64
            );
            print_stats(&summary.stats);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Eval {
            split,
            phrasing,
            instances,
            sampler,
            seed,
            threads,
            json,
            triage,
            triage_all,
            compare_model,
            masks,
            categories,
            oracle_geometry,
            oracle_parse,
            oracle_frames,
            report: report_path,
        }) => {
            if instances == 0 {
                bail!("--instances 0: evaluate at least one instance (Table 1 uses 1200)");
            }
            let threads = threads.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            let cfg = eval::EvalConfig {
                split: split.into(),
                phrasing: match phrasing {
                    PhrasingArg::Train => datagen::grammar::Phrasing::Train,
                    PhrasingArg::HeldOut => datagen::grammar::Phrasing::HeldOut,
                },
                instances,
                seed,
                sampler: sampler.kind(),
                diffusion: sampler.diffusion(),
                threads,
                model_dir: sampler.model_dir(),
                triage,
                triage_all,
                geometry: if oracle_geometry {
                    pipeline::SamplingGeometry::Truth
                } else {
                    pipeline::SamplingGeometry::Observed
                },
                oracle_parse,
                frames: if oracle_frames {
                    sport_viz::scene::observed::ObjectFrames::Scene
                } else {
                    sport_viz::scene::observed::ObjectFrames::Observed
                },
                masks: match masks {
                    MasksArg::Truth => eval::Masks::Truth,
                    MasksArg::Segmented => eval::Masks::Segmented,
                },
                novel_only: matches!(categories, CategoriesArg::Novel),
                command: std::iter::once("sport-viz".to_string())
                    .chain(std::env::args().skip(1))
                    .collect::<Vec<_>>()
                    .join(" "),
            };
            let pb = indicatif::ProgressBar::new(instances);
            pb.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} evaluating [{bar:40}] {pos}/{len} instances, {per_sec}, eta {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            if let Some(model_b) = compare_model {
                pb.set_length(2 * instances);
                let offset = std::sync::atomic::AtomicU64::new(0);
                let cmp = eval::compare(&cfg, &model_b, cfg.triage.as_deref(), &|n| {
                    // Two passes over the instances: the bar runs once over both.
                    let base = offset.load(std::sync::atomic::Ordering::Relaxed);
                    if n == instances {
                        offset.store(instances, std::sync::atomic::Ordering::Relaxed);
                    }
                    pb.set_position(base + n)
                })?;
                pb.finish_and_clear();
                if json {
                    println!("{}", serde_json::to_string_pretty(&cmp)?);
                } else {
                    println!("model A: {}", cfg.model_dir.display());
                    print!("{}", eval::format_table(&cmp.a));
                    println!("\nmodel B: {}", model_b.display());
                    print!("{}", eval::format_table(&cmp.b));
                    println!(
                        "\n{} instance(s) where A and B differ:",
                        cmp.differences.len()
                    );
                    for d in &cmp.differences {
                        println!(
                            "  {:5} {:12} A {:17} B {:17} {}{}",
                            d.index,
                            d.relation,
                            d.a.as_str(),
                            d.b.as_str(),
                            d.instruction,
                            d.recording
                                .as_ref()
                                .map(|r| format!("  [{r}]"))
                                .unwrap_or_default()
                        );
                    }
                }
                return Ok(ExitCode::SUCCESS);
            }
            let report = eval::evaluate(&cfg, &|n| pb.set_position(n))?;
            pb.finish_and_clear();
            if let Some(path) = &report_path {
                let bytes = serde_json::to_vec(&report)?;
                sport_viz::util::write_atomic(path, &bytes)
                    .with_context(|| format!("writing the report {}", path.display()))?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", eval::format_table(&report));
                if !report.triage.is_empty() {
                    println!(
                        "{} triage recording(s) in {}",
                        report.triage.len(),
                        cfg.triage
                            .as_ref()
                            .map(|p| p.display().to_string())
                            .unwrap_or_default()
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Dataset(DatasetCommand::Show { dir, instance, out })) => {
            let (s, meta, goal) = datagen::show_instance(&dir, instance)?;
            scene::write_scene(&s, &out)?;
            let t = goal.translation;
            println!(
                "wrote {}: \"{}\" ({}), goal ({:.3}, {:.3}, {:.3}) m",
                out.display(),
                meta.instruction,
                meta.relation.as_str(),
                t.x,
                t.y,
                t.z
            );
            println!(
                "record it with: sport-viz {} --instruction 0",
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Dataset(DatasetCommand::Stats { dir })) => {
            let shards = datagen::read_dataset(&dir)?;
            let mut stats = datagen::Stats::new();
            for (_, c) in &shards {
                datagen::merge_stats(&mut stats, &c.stats);
            }
            let count: usize = shards.iter().map(|(_, c)| c.instances.len()).sum();
            println!(
                "{}: {} shard(s), {count} instances",
                dir.display(),
                shards.len()
            );
            print_stats(&stats);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Model(ModelCommand::Check { dir })) => model_check(&dir),
        Some(Command::Objects(ObjectsCommand::List { split })) => {
            let splits: Vec<assets::Split> = match split {
                Some(s) => vec![s.into()],
                None => vec![assets::Split::Train, assets::Split::Test],
            };
            for sp in splits {
                match assets::library(sp) {
                    Ok(lib) => {
                        println!("{} split: {} object kinds", sp.as_str(), lib.len());
                        for a in lib {
                            let size = a.nominal_size_m();
                            println!(
                                "  {:<52} {:<8} {:<18} {:<22} ~{:.3} x {:.3} x {:.3} m",
                                a.asset_id,
                                a.color.map(|c| c.0).unwrap_or("any"),
                                a.label,
                                a.synonyms.join(", "),
                                size[0],
                                size[1],
                                size[2]
                            );
                        }
                    }
                    Err(e) => println!("{} split: unavailable: {e}", sp.as_str()),
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        None => run(cli.run),
    }
}

fn print_stats(stats: &datagen::Stats) {
    println!("relation      accepted  attempts  rejected  (no pose / collision / unstable / displaced / lost in settle / unnameable / hidden / other)");
    for (r, s) in stats {
        println!(
            "{:<12} {:>9} {:>9} {:>8.1}%  ({} / {} / {} / {} / {} / {} / {} / {})",
            r.as_str(),
            s.accepted,
            s.attempts,
            s.rejection_rate() * 100.0,
            s.no_pose,
            s.collision,
            s.unstable,
            s.others_displaced,
            s.relation_lost_in_settle,
            s.unnameable,
            s.not_visible,
            s.other
        );
    }
}

fn print_info(s: &scene::Scene) {
    println!("scene '{}': {} objects", s.name, s.objects.len());
    for o in &s.objects {
        let t = o.world_from_object.translation;
        let size = o.size_m();
        println!(
            "  {:>2}  {:<16} {:<8} at ({:+.3}, {:+.3}, {:+.3}) m, size {:.3} x {:.3} x {:.3} m",
            o.id,
            format!("{} {}", o.color_name, o.label),
            o.category,
            t.x,
            t.y,
            t.z,
            size.x,
            size.y,
            size.z
        );
    }
    for (k, ins) in s.instructions.iter().enumerate() {
        println!("  instruction {k}: \"{}\"", ins.text);
    }
}

fn slug(text: &str) -> String {
    let s: String = text
        .to_lowercase()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let parts: Vec<&str> = s.split('-').filter(|p| !p.is_empty()).collect();
    parts.join("-").chars().take(60).collect()
}

fn run(args: RunArgs) -> Result<ExitCode> {
    let path = args.scene.context("give a scene file (.mcap)")?;
    let mut capture_report = None;
    // Streamed, never read whole: a bag may be many GiB. A file that is not a readable bag is
    // read as a scene file (whose reader names what is wrong with it).
    let bag_index = sport_viz::bag::BagIndex::of_file(&path).ok();
    let s = if let Some(index) = bag_index.filter(|i| i.is_bag()) {
        // A ROS 2 bag: import the frame (table plane, clusters) instead of a scene description.
        let choice = sport_viz::bag::TopicChoice {
            color: args.color_topic.clone(),
            depth: args.depth_topic.clone(),
            info: args.info_topic.clone(),
        };
        let (s, report, topics) = sport_viz::bag::scene_from_bag_file(
            &index,
            &path,
            &choice,
            args.at,
            args.frames as usize,
        )?;
        println!(
            "bag: colour {}, depth {}, camera_info {}; {} object(s) found",
            topics[0],
            topics[1],
            topics[2],
            s.objects.len()
        );
        for c in report.clusters.iter().filter(|c| c.kept) {
            println!("  {}", c.reason);
        }
        capture_report = Some(report);
        s
    } else {
        scene::read_scene(&path)?
    };
    let command = match args.cmd {
        Some(c) => c,
        None => match s.instructions.get(args.instruction) {
            Some(ins) => ins.text.clone(),
            None if s.instructions.is_empty() => bail!("{} stores no instructions: give one with --cmd \"...\"", path.display()),
            None => bail!(
                "{} has {} instruction(s) (0..{}), not {}: pick one with --instruction or give --cmd",
                path.display(),
                s.instructions.len(),
                s.instructions.len() - 1,
                args.instruction
            ),
        },
    };
    // --interactive streams to a viewer unless told to save; with no viewer listening it saves
    // instead (the gRPC sink would drop everything without a word).
    let mut connect = match (&args.connect, args.interactive && args.save.is_none()) {
        (Some(u), _) if !u.is_empty() => Some(u.clone()),
        (Some(_), _) | (None, true) => Some(viz::DEFAULT_VIEWER_URL.to_owned()),
        (None, false) => None,
    };
    if let Some(url) = &connect {
        if !viz::viewer_reachable(url)? {
            if args.connect.is_some() {
                anyhow::bail!(
                    "no Rerun viewer is listening at {url}: start one first (`rerun`, from \
                     pip install rerun-sdk==0.36.3), or leave out --connect to save a .rrd file"
                );
            }
            eprintln!(
                "note: no Rerun viewer is listening at {url} (start one with `rerun` to watch \
                 live); saving the recording to a file instead"
            );
            connect = None;
        }
    }
    let sinks = viz::Sinks {
        save: match (&args.save, &connect) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(_)) => None,
            (None, None) => Some(default_recording_path(&path, &command)?),
        },
        connect,
    };
    let opts = pipeline::RunOptions {
        sampler: args.sampler.kind(),
        seed: args.seed,
        ..Default::default()
    };
    // Load the model before the recording starts: a bad model is an error, not a recording.
    let mut sampler = args.sampler.build(args.seed)?;
    let mut recording = viz::Recording::start(&format!("{} — {}", s.name, command), &sinks)?;
    if let Some(report) = &capture_report {
        recording.log_capture(report);
    }
    let result = if args.interactive {
        let stdin = std::io::stdin();
        let mut results = sport_viz::interactive::run(
            &s,
            &command,
            &opts,
            sampler.as_mut(),
            &mut recording,
            stdin.lock(),
            std::io::stdout(),
        );
        let saved = finish_recording(recording)?;
        if let Some(p) = saved {
            println!("recording: {}", p.display());
        }
        return Ok(match results.pop() {
            Some(Ok(_)) => ExitCode::SUCCESS,
            _ => ExitCode::from(2),
        });
    } else {
        pipeline::run_with(&s, &command, &opts, sampler.as_mut(), &mut recording)
    };
    // The recording is kept on failure too: it shows the scene and where the run stopped.
    let saved = finish_recording(recording)?;
    let where_ = saved
        .map(|p| format!("recording: {}", p.display()))
        .unwrap_or_else(|| "recording streamed to the viewer".into());
    match result {
        Ok(report) => {
            print!("{}", pipeline::summary(&s, &report));
            println!("{where_}");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!("error: {e}");
            eprintln!("{where_}");
            Ok(ExitCode::from(2))
        }
    }
}

/// `sport-viz model check DIR`: the static checks, then (when they pass) one placement with the
/// model on a generated scene through the same sampler and pipeline as a run (two DDIM steps).
fn model_check(dir: &Path) -> Result<ExitCode> {
    // A served model has no files to check: its hello (kind, metadata) is checked on connect,
    // and the placement below exercises every call.
    let mut served_sampler = false;
    let check = if model::served::is_url(&dir.to_string_lossy()) {
        served_sampler = model::sport::SportModel::load(dir)?.is_served_sampler();
        model::check::FolderCheck::default()
    } else {
        model::check::check_folder(dir)?
    };
    println!("model folder {}", dir.display());
    for p in &check.ports {
        println!("  {p}");
    }
    for (k, v) in &check.metadata {
        let v: String = v.chars().take(70).collect();
        println!("  {k} = {v}");
    }
    let mut problems: Vec<String> = check.problems.iter().map(|p| p.to_string()).collect();
    if problems.is_empty() {
        let scene = sim::generate(&sim::SceneConfig::default().seed(0).object_count(4))?;
        let command = scene
            .instructions
            .first()
            .map(|i| i.text.clone())
            .context("the generated check scene has no instruction")?;
        let diffusion = sport_viz::sampler::diffusion::DiffusionOptions {
            // A served sampler takes no steps.
            steps: (!served_sampler).then_some(2),
            ..Default::default()
        };
        let placed = pipeline::SamplerKind::Diffusion
            .build(dir, diffusion, 0)
            .map_err(anyhow::Error::from)
            .and_then(|mut sampler| {
                let opts = pipeline::RunOptions {
                    sampler: pipeline::SamplerKind::Diffusion,
                    ..Default::default()
                };
                Ok(pipeline::run_with(
                    &scene,
                    &command,
                    &opts,
                    sampler.as_mut(),
                    &mut (),
                )?)
            });
        match placed {
            Ok(report) => println!(
                "  a placement on a generated scene (\"{command}\"{}): goal at ({:.3}, {:.3}, {:.3}) m",
                if served_sampler { "" } else { ", 2 DDIM steps" },
                report.goal_pose.translation.x,
                report.goal_pose.translation.y,
                report.goal_pose.translation.z
            ),
            Err(e) => problems.push(format!(
                "a placement on a generated scene (\"{command}\"): {e:#}\n    fix: see docs/model-interface.md"
            )),
        }
    }
    if problems.is_empty() {
        println!("ok: the model matches the interface");
        return Ok(ExitCode::SUCCESS);
    }
    println!("{} problem(s):", problems.len());
    for p in &problems {
        println!("- {p}");
    }
    Ok(ExitCode::from(1))
}

/// Completes the recording; a viewer that went away mid-stream is a warning when the file was
/// saved anyway (the run's result still stands).
fn finish_recording(recording: viz::Recording) -> Result<Option<PathBuf>> {
    match recording.finish() {
        Err(viz::VizError::StreamLost { saved, detail }) => {
            eprintln!(
                "warning: the viewer stream was cut ({detail}); the recording is saved whole"
            );
            Ok(Some(saved))
        }
        other => Ok(other?),
    }
}

fn default_recording_path(scene_path: &Path, command: &str) -> Result<PathBuf> {
    let dir = PathBuf::from("recordings");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = scene_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    Ok(dir.join(format!("{stem}-{}.rrd", slug(command))))
}
