//! `sport-viz`: the command line. Argument parsing and error reporting only; the work is in the
//! library.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use sport_viz::{bench, pipeline, scene, sim, viz};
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
    /// Goal-pose sampler.
    #[arg(long, value_enum, default_value_t = SamplerArg::Region)]
    sampler: SamplerArg,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SamplerArg {
    /// Baseline: sample inside the relation's region, reject collisions.
    Region,
}

#[derive(Subcommand)]
enum Command {
    /// Create or inspect scene files.
    #[command(subcommand)]
    Scene(SceneCommand),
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match real_main(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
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
        Some(Command::Scene(SceneCommand::Info { scene: path })) => {
            print_info(&scene::read_scene(&path)?);
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Bench {
            scenes,
            checks,
            threads,
        }) => {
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
            Ok(ExitCode::SUCCESS)
        }
        None => run(cli.run),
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
    let s = scene::read_scene(&path)?;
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
    let sinks = viz::Sinks {
        save: match (&args.save, &args.connect) {
            (Some(p), _) => Some(p.clone()),
            (None, Some(_)) => None,
            (None, None) => Some(default_recording_path(&path, &command)?),
        },
        connect: args
            .connect
            .map(|u| if u.is_empty() { None } else { Some(u) }),
    };
    let opts = pipeline::RunOptions {
        sampler: match args.sampler {
            SamplerArg::Region => pipeline::SamplerKind::Region,
        },
        seed: args.seed,
        ..Default::default()
    };
    let mut recording = viz::Recording::start(&format!("{} — {}", s.name, command), &sinks)?;
    let result = pipeline::run(&s, &command, &opts, &mut recording);
    // The recording is kept on failure too: it shows the scene and where the run stopped.
    let saved = recording.finish()?;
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

fn default_recording_path(scene_path: &Path, command: &str) -> Result<PathBuf> {
    let dir = PathBuf::from("recordings");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let stem = scene_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    Ok(dir.join(format!("{stem}-{}.rrd", slug(command))))
}
