//! `sport-viz model check DIR|URL`: a model folder or server against the interface
//! (docs/model-interface.md), then one placement with it.

use anyhow::{Context, Result};
use clap::Subcommand;
use sport_viz::sampler::diffusion::DiffusionOptions;
use sport_viz::{model, pipeline, sim};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Check a model folder against the interface (docs/model-interface.md): every port,
    /// dimension and metadata key, then a placement with it on a generated scene. Lists every
    /// problem with what to do; exit status 1 if there is one. A served model (tcp://HOST:PORT)
    /// is checked by its greeting and the placement.
    Check {
        /// The model folder, or a model server's tcp:// URL.
        dir: PathBuf,
    },
}

impl ModelCommand {
    pub fn run(self) -> Result<ExitCode> {
        match self {
            ModelCommand::Check { dir } => model_check(&dir),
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
        let diffusion = DiffusionOptions {
            // A served sampler takes no steps.
            steps: (!served_sampler).then_some(2),
            ..Default::default()
        };
        let placed = pipeline::SamplerSpec::new(pipeline::SamplerKind::Diffusion)
            .model_dir(dir)
            .diffusion(diffusion)
            .build(0)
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
