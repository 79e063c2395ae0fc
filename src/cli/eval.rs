//! `sport-viz eval`: Table 1 (pose accuracy, physical realism, overall success) on unseen
//! objects, with triage recordings of the failures and model comparison.

use super::args;
use anyhow::{bail, Context, Result};
use clap::Args;
use sport_viz::{eval, pipeline};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct EvalCommand {
    #[arg(long, value_enum, default_value_t = args::SplitArg::Test)]
    pub split: args::SplitArg,
    /// Phrasings of the instructions: those seen in training, or only held-out ones.
    #[arg(long, value_enum, default_value_t = args::PhrasingArg::Train)]
    pub phrasing: args::PhrasingArg,
    #[arg(long, default_value_t = 200)]
    pub instances: u64,
    #[command(flatten)]
    pub sampler: args::SamplerArgs,
    /// Seed of the evaluation instances.
    #[arg(long, default_value_t = eval::EVAL_SEED)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the full report (every instance) as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write one recording per failure into this folder, named by failure kind, plus
    /// `triage.rrd` (every failure on one `instance` timeline), `index.html` (counts and
    /// top-down thumbnails) and `summary.md`.
    #[arg(long)]
    pub triage: Option<PathBuf>,
    /// With --triage: every instance is a case of triage.rrd and index.html, not only the
    /// failures.
    #[arg(long, requires = "triage")]
    pub triage_all: bool,
    /// Evaluate a second model (folder) on the same instances and seeds, list the instances
    /// where the two differ, and (with --triage DIR) write `DIR/compare-NNNNN.rrd` for each:
    /// this model's run with the other model's goal beside it.
    #[arg(long)]
    pub compare_model: Option<PathBuf>,
    /// Object masks: the simulator's (the paper's SPORT*), or our own segmentation of the
    /// noisy rendering, each segment named after the object it overlaps most.
    #[arg(long, value_enum, default_value_t = MasksArg::Truth)]
    pub masks: MasksArg,
    /// Only instances whose movable and reference objects are of categories training never
    /// saw.
    #[arg(long, value_enum, default_value_t = CategoriesArg::All)]
    pub categories: CategoriesArg,
    /// Diagnostic oracle: physics guidance and selection see the simulator's true shapes
    /// instead of the observed clouds' hulls (to measure what that was worth; never a
    /// result).
    #[arg(long)]
    pub oracle_geometry: bool,
    /// Diagnostic oracle: the instance's truth instead of the parse.
    #[arg(long)]
    pub oracle_parse: bool,
    /// Diagnostic oracle: the sampler knows each object by the simulator's pose (its frame
    /// and rotation) instead of the middle of its cloud's footprint on the table.
    #[arg(long)]
    pub oracle_frames: bool,
    /// Also write the full report (JSON, with the command) to this file, atomically.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum MasksArg {
    Truth,
    Segmented,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CategoriesArg {
    All,
    Novel,
}

impl From<MasksArg> for eval::Masks {
    fn from(m: MasksArg) -> Self {
        match m {
            MasksArg::Truth => eval::Masks::Truth,
            MasksArg::Segmented => eval::Masks::Segmented,
        }
    }
}

impl EvalCommand {
    pub fn run(self) -> Result<ExitCode> {
        let EvalCommand {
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
        } = self;
        if instances == 0 {
            bail!("--instances 0: evaluate at least one instance (Table 1 uses 1200)");
        }
        let threads = args::threads_or_all(threads);
        let cfg = eval::EvalConfig {
            split: split.into(),
            phrasing: phrasing.into(),
            instances,
            seed,
            sampler: sampler.spec(),
            threads,
            triage,
            triage_all,
            geometry: if oracle_geometry {
                pipeline::SamplingGeometry::Truth
            } else {
                pipeline::SamplingGeometry::Observed
            },
            oracle_parse,
            frames: if oracle_frames {
                sport_viz::cloud::observed::ObjectFrames::Scene
            } else {
                sport_viz::cloud::observed::ObjectFrames::Observed
            },
            masks: masks.into(),
            novel_only: matches!(categories, CategoriesArg::Novel),
            command: std::iter::once("sport-viz".to_string())
                .chain(std::env::args().skip(1))
                .collect::<Vec<_>>()
                .join(" "),
        };
        if let Some(model_b) = compare_model {
            // Two passes over the instances: the bar runs once over both.
            let pb = args::Bar::counting("evaluating", 2 * instances);
            let cmp = eval::compare(&cfg, &model_b, cfg.triage.as_deref(), &pb);
            pb.clear();
            let cmp = cmp?;
            if json {
                println!("{}", serde_json::to_string_pretty(&cmp)?);
            } else {
                print_comparison(&cfg, &model_b, &cmp);
            }
            return Ok(ExitCode::SUCCESS);
        }
        let pb = args::Bar::counting("evaluating", instances);
        let report = eval::evaluate(&cfg, &pb);
        pb.clear();
        let report = report?;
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
}

/// Both models' tables and the instances where they differ (with their recordings).
fn print_comparison(cfg: &eval::EvalConfig, model_b: &std::path::Path, cmp: &eval::Comparison) {
    println!("model A: {}", cfg.sampler.model_dir.display());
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
