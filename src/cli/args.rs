//! Arguments several commands share, each defined once with its conversion to the library's
//! type, and the progress bar the library's [`Progress`] reports draw.

use clap::Args;
use sport_viz::pipeline::{SamplerKind, SamplerSpec};
use sport_viz::sampler::diffusion::{self, DiffusionOptions, Selection, Solver, TextInput};
use sport_viz::util::Progress;
use sport_viz::{assets, datagen, model};
use std::path::PathBuf;

#[derive(Args, Clone)]
pub struct SamplerArgs {
    /// Goal-pose sampler.
    #[arg(long, value_enum, default_value_t = SamplerArg::Diffusion)]
    sampler: SamplerArg,
    /// Model folder (encoder.onnx, denoiser.onnx) for the diffusion sampler (default: the
    /// committed models/sport-minilm).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Diffusion samples drawn per placement, in one batch (see --select). Default: 8 (the
    /// paper's setting is 1: `--samples 1 --steps 200`).
    #[arg(long, default_value_t = diffusion::PRODUCT_SAMPLES as u64, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Denoising steps: the model's T (200) runs DDPM, the paper's sampler; fewer runs the fast
    /// --solver (deterministic) on the same model, about T/N times faster per sample.
    /// Default: 10 steps of DPM-Solver++.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    steps: Option<u64>,
    /// Solver for steps below the model's T: `ddim` (evenly strided timesteps) or
    /// `dpm-solver` (DPM-Solver++ 2M, second order, on a log-SNR grid; one network call per step
    /// like DDIM). Default: `dpm-solver` for the default steps, `ddim` for a given --steps.
    #[arg(long, value_enum)]
    solver: Option<SolverArg>,
    /// Which of the K samples is used: the first that passes the rapier realism check on the
    /// observed scene (`physics`, the default), the least penetrating (`penetration`), or the
    /// first that is realistic and whose parsed relation holds (`full`: uses the relation's
    /// geometry, which the model should learn).
    #[arg(long, value_enum, default_value_t = SelectArg::Physics)]
    select: SelectArg,
    /// With `--select physics` or `full`: do not prefer the candidates that the depth image
    /// shows clear of the other objects' unseen backs (by default a realistic candidate with no
    /// point hidden just behind a neighbour's seen surface is taken first).
    #[arg(long)]
    ignore_hidden: bool,
    /// With `--select physics` or `full`: batches of --samples more to draw, one at a time,
    /// while no candidate drawn so far passes every check (realistic on the observed scene,
    /// clear of the hidden backs; for `full` the relation too). Default: 2 with more than one
    /// sample, 0 with one (the paper's single sample stays single).
    #[arg(long)]
    redraws: Option<u64>,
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
    /// With physics guidance on: where the height of a relation that rests the object on the
    /// table (all but "on top of") is decoded: `table` (a sample overlapping a neighbour is then
    /// seen colliding and guided out, not stood on its edge) or `seen` (over the seen surfaces
    /// under it, the model's own rule: what `--guidance 0`, the paper's setting, always uses).
    /// Default: `table`.
    #[arg(long, value_enum)]
    planar_height: Option<PlanarHeightArg>,
    /// Physics guidance keeps each sample this many millimetres from the other objects' seen
    /// columns (their unseen backs reach further; the table and the object it is to stand on
    /// keep 1 mm). Default: 15.
    #[arg(long, value_parser = non_negative_mm)]
    object_clearance_mm: Option<f32>,

    /// With `--select physics` or `full`: among the candidates that pass, take the one that
    /// leaves the seen neighbours the most room, up to this many millimetres (the first drawn
    /// among equals); 0: the first that passes. Default: 40.
    #[arg(long, value_parser = non_negative_mm)]
    prefer_room_mm: Option<f32>,

    /// With `--select physics` or `full`, when no candidate passes every check: move the least
    /// penetrating ones sideways on the table, in rings 10 mm apart up to this many
    /// millimetres, and take the nearest move that passes (and keeps the relation each held on
    /// the observed scene). 0: no moves; at most 300. Default: 40 with more than one sample, 0
    /// with one (the paper's single sample stays as drawn).
    #[arg(long, value_parser = non_negative_mm)]
    nudge_mm: Option<f32>,

    /// With `--select physics` or `full` and a room preference: when the candidate taken
    /// leaves the seen neighbours less room than this many millimetres (up to
    /// `--prefer-room-mm`), move it on the table, in rings 10 mm apart up to 30 mm, to the
    /// nearest place that leaves this much (else the roomiest) and still passes every check
    /// and keeps the relation: the unseen backs need the room. 0: never moved. Default: 30
    /// with more than one sample, 0 with one.
    #[arg(long, value_parser = non_negative_mm)]
    seek_room_mm: Option<f32>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PlanarHeightArg {
    Table,
    Seen,
}

/// A length in millimetres: finite and not negative.
fn non_negative_mm(s: &str) -> Result<f32, NotALength> {
    match s.parse::<f32>() {
        Ok(mm) if mm.is_finite() && mm >= 0.0 => Ok(mm),
        _ => Err(NotALength(s.to_string())),
    }
}

#[derive(Debug, thiserror::Error)]
#[error("'{0}' is not a length in millimetres (a number >= 0)")]
struct NotALength(String);

impl SamplerArgs {
    /// The library's sampler description: what [`SamplerSpec::build`] makes a sampler of.
    pub fn spec(&self) -> SamplerSpec {
        SamplerSpec::new(self.sampler.into())
            .model_dir(
                self.model
                    .clone()
                    .unwrap_or_else(model::sport::default_model_dir),
            )
            .diffusion(DiffusionOptions {
                samples: self.samples as usize,
                steps: self.steps.map(|n| n as usize),
                // A given --steps keeps its meaning (DDIM below T, DDPM at T) unless a solver
                // is named; the product's default steps run DPM-Solver++.
                solver: match (self.solver, self.steps) {
                    (Some(s), _) => s.into(),
                    (None, Some(_)) => Solver::Ddim,
                    (None, None) => Solver::DpmSolver,
                },
                select: self.select.into(),
                guidance: self.guidance,
                text: self.text.into(),
                avoid_hidden: !self.ignore_hidden,
                redraws: match self.redraws {
                    Some(n) => n as usize,
                    None if self.samples > 1 => diffusion::PRODUCT_REDRAWS,
                    None => 0,
                },
                planar_on_table: match self.planar_height {
                    Some(h) => h == PlanarHeightArg::Table,
                    None => DiffusionOptions::product().planar_on_table,
                },
                object_clearance_m: self
                    .object_clearance_mm
                    .map_or(DiffusionOptions::product().object_clearance_m, |mm| {
                        mm * 1e-3
                    }),
                prefer_room_m: self
                    .prefer_room_mm
                    .map_or(DiffusionOptions::product().prefer_room_m, |mm| mm * 1e-3),
                nudge_m: match self.nudge_mm {
                    Some(mm) => mm * 1e-3,
                    None if self.samples > 1 => DiffusionOptions::product().nudge_m,
                    None => 0.0,
                },
                seek_room_m: match self.seek_room_mm {
                    Some(mm) => mm * 1e-3,
                    None if self.samples > 1 => DiffusionOptions::product().seek_room_m,
                    None => 0.0,
                },
                ..DiffusionOptions::product()
            })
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

impl From<SamplerArg> for SamplerKind {
    fn from(s: SamplerArg) -> Self {
        match s {
            SamplerArg::Diffusion => SamplerKind::Diffusion,
            SamplerArg::Region => SamplerKind::Region,
            SamplerArg::Random => SamplerKind::Random,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TextArg {
    Parsed,
    Raw,
}

impl From<TextArg> for TextInput {
    fn from(t: TextArg) -> Self {
        match t {
            TextArg::Parsed => TextInput::Parsed,
            TextArg::Raw => TextInput::Raw,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SolverArg {
    Ddim,
    DpmSolver,
}

impl From<SolverArg> for Solver {
    fn from(s: SolverArg) -> Self {
        match s {
            SolverArg::Ddim => Solver::Ddim,
            SolverArg::DpmSolver => Solver::DpmSolver,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SelectArg {
    Penetration,
    Physics,
    Full,
}

impl From<SelectArg> for Selection {
    fn from(s: SelectArg) -> Self {
        match s {
            SelectArg::Penetration => Selection::Penetration,
            SelectArg::Physics => Selection::Physics,
            SelectArg::Full => Selection::Full,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SplitArg {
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
pub enum PhrasingArg {
    Train,
    HeldOut,
}

impl From<PhrasingArg> for datagen::grammar::Phrasing {
    fn from(p: PhrasingArg) -> Self {
        match p {
            PhrasingArg::Train => datagen::grammar::Phrasing::Train,
            PhrasingArg::HeldOut => datagen::grammar::Phrasing::HeldOut,
        }
    }
}

/// `--threads`, defaulting to every core.
pub fn threads_or_all(threads: Option<usize>) -> usize {
    threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// A terminal progress bar drawn from the library's [`Progress`] reports.
pub struct Bar {
    bar: std::sync::Mutex<indicatif::ProgressBar>,
    /// Each stage the library starts gets a bar of its own, labelled with its name.
    named_stages: bool,
}

impl Bar {
    /// A bar for one long stage: "{label} [====] 12/300 instances, 4.1/s, eta 1m".
    pub fn counting(label: &str, len: u64) -> Bar {
        let bar = indicatif::ProgressBar::new(len);
        bar.set_style(
            indicatif::ProgressStyle::with_template(&format!(
                "{{spinner}} {label} [{{bar:40}}] {{pos}}/{{len}} instances, {{per_sec}}, eta {{eta}}"
            ))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Bar {
            bar: std::sync::Mutex::new(bar),
            named_stages: false,
        }
    }

    /// A bar per stage, named by the library ("preparing scenes", "2 threads", ...).
    pub fn stages() -> Bar {
        Bar {
            bar: std::sync::Mutex::new(indicatif::ProgressBar::hidden()),
            named_stages: true,
        }
    }

    fn current(&self) -> indicatif::ProgressBar {
        // A bar is only drawn: one a panicking thread held is still fine to draw.
        match self.bar.lock() {
            Ok(b) => b.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    pub fn clear(&self) {
        self.current().finish_and_clear();
    }
}

impl Progress for Bar {
    fn start(&self, what: &str, len: u64) {
        if !self.named_stages {
            self.current().set_length(len);
            return;
        }
        let bar = indicatif::ProgressBar::new(len);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg:>18} [{bar:30}] {pos}/{len} {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_message(what.to_string());
        match self.bar.lock() {
            Ok(mut b) => *b = bar,
            Err(poisoned) => *poisoned.into_inner() = bar,
        }
    }

    fn advance(&self, n: u64) {
        self.current().inc(n);
    }

    fn finish(&self) {
        self.clear();
    }
}
