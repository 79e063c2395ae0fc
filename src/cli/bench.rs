//! `sport-viz bench`: the figures of docs/benchmarks.md (render, settle checks, dataset
//! generation against PyBullet, the diffusion sampler, a served model's transport).

use super::args;
use anyhow::{bail, Result};
use clap::Args;
use sport_viz::{bench, model};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct BenchCommand {
    /// Scenes to prepare.
    #[arg(long, default_value_t = 8)]
    pub scenes: usize,
    /// Realism checks per pass.
    #[arg(long, default_value_t = 3000)]
    pub checks: usize,
    /// Threads of the parallel pass (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also benchmark dataset generation on this many instances, with the same workload
    /// run in PyBullet side by side (needs pybullet in .venv).
    #[arg(long)]
    pub generation: Option<usize>,
    /// Only time the diffusion sampler (text encoder + scene encoder + every step) at batch
    /// 1 on one core, and its throughput at larger batches.
    #[arg(long)]
    pub diffusion: bool,
    /// Model folder for --diffusion (default: the committed models/sport-minilm).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Repeats per figure of --diffusion (the median is printed).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Only time a served model (`tcp://HOST:PORT`, e.g. training/sport_train/serve.py)
    /// against the ONNX folder of --model in the same run: per denoising step, the
    /// server's own compute and what the transport adds.
    #[arg(long)]
    pub served: Option<String>,
}

impl BenchCommand {
    pub fn run(self) -> Result<ExitCode> {
        let BenchCommand {
            scenes,
            checks,
            threads,
            generation,
            diffusion,
            model: model_dir,
            repeats,
            served,
        } = self;
        if let Some(url) = served {
            let dir = model_dir.unwrap_or_else(model::sport::default_model_dir);
            let report = bench::served_overhead(&dir, &url, repeats)?;
            print!("{report}");
            return Ok(ExitCode::SUCCESS);
        }
        if diffusion {
            let dir = model_dir.unwrap_or_else(model::sport::default_model_dir);
            let bar = args::Bar::stages();
            let report = bench::diffusion_latency(&dir, repeats, &[8, 32, 128], &bar)?;
            print!("{report}");
            let blocked = bench::blocked_placement(&dir, repeats, &bar)?;
            print!("{blocked}");
            return Ok(ExitCode::SUCCESS);
        }
        let threads = args::threads_or_all(threads);
        if scenes == 0 || checks == 0 || threads == 0 {
            bail!("--scenes, --checks and --threads must be positive");
        }
        let bar = args::Bar::stages();
        let report = bench::run(scenes, checks, threads, &bar)?;
        println!("{report}");
        if let Some(n) = generation.filter(|&n| n > 0) {
            let root = std::env::current_dir()?;
            let (py, script) = (
                root.join(".venv/bin/python"),
                root.join("tests/py/pybullet_workload.py"),
            );
            let peer = (py.exists() && script.exists()).then_some((py.as_path(), script.as_path()));
            if peer.is_none() {
                eprintln!("note: no .venv/bin/python or tests/py/pybullet_workload.py here (run from the repository after `bash .ci/setup`): PyBullet peer skipped");
            }
            println!("{}", bench::run_generation(n, peer, &bar)?);
        }
        Ok(ExitCode::SUCCESS)
    }
}
