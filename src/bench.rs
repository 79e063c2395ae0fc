//! The `sport-viz bench` figures: scene render time, and settle-check (physical-realism check)
//! throughput on one core and on all cores.

use crate::geometry::Pose3;
use crate::language;
use crate::physics::{check_placement, BodySpec, RealismThresholds};
use crate::sampler::diffusion::DiffusionOptions;
use crate::sampler::RegionSampler;
use crate::scene::Scene;
use crate::sim::render::Renderer;
use crate::sim::{self, SceneConfig};
use crate::util::Progress;
use std::time::Instant;

/// Why a benchmark could not run (each wraps the part's own error).
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("no placements to check: the region sampler found none")]
    NoPlacements,
    #[error("a benchmark thread panicked")]
    ThreadPanicked,
    #[error("benchmark inputs are inconsistent: {0}")]
    Inconsistent(&'static str),
    #[error("the PyBullet peer failed: {0}")]
    Peer(String),
    #[error("benchmark scratch files: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Render(#[from] crate::sim::render::RenderError),
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneFileError),
    #[error(transparent)]
    Language(#[from] crate::language::LanguageError),
    #[error(transparent)]
    Cloud(#[from] crate::cloud::CloudError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Sampler(#[from] crate::sampler::SamplerError),
    #[error(transparent)]
    Physics(#[from] crate::physics::PhysicsError),
    #[error(transparent)]
    Gen(#[from] crate::datagen::GenError),
    #[error(transparent)]
    Sample(#[from] crate::model::ddpm::SampleError<crate::model::ModelError>),
}

/// One prepared realism check: a scene and a placement that passed the region sampler.
struct Job {
    scene: Scene,
    movable_id: u16,
    pose: Pose3,
}

fn run_job(job: &Job, thresholds: &RealismThresholds) -> bool {
    let movable = job
        .scene
        .object(job.movable_id)
        .expect("job built from this scene");
    let others = BodySpec::all_except(&job.scene.objects, job.movable_id);
    let placed = BodySpec::at(movable, job.pose);
    check_placement(&job.scene.table, &others, &placed, thresholds, &mut ())
        .map(|r| r.realistic)
        .unwrap_or(false)
}

/// The figures of one benchmark run.
#[derive(Debug, Clone)]
pub struct BenchReport {
    pub render_width: u32,
    pub render_height: u32,
    pub render_ms_mean: f64,
    pub checks: usize,
    pub single_core_checks_per_sec: f64,
    pub threads: usize,
    pub parallel_checks_per_sec: f64,
    pub realistic_fraction: f64,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        writeln!(
            f,
            "scene render ({}x{}, rasterised): {:.2} ms per frame",
            self.render_width, self.render_height, self.render_ms_mean
        )?;
        writeln!(
            f,
            "settle check, 1 thread:        {:.1} checks/s",
            self.single_core_checks_per_sec
        )?;
        writeln!(
            f,
            "settle check, {} threads:       {:.1} checks/s ({:.1} per core)",
            self.threads,
            self.parallel_checks_per_sec,
            self.parallel_checks_per_sec / self.threads as f64
        )?;
        write!(
            f,
            "({} checks over {:.0}% realistic placements)",
            self.checks,
            self.realistic_fraction * 100.0
        )
    }
}

/// Runs the benchmark on `scenes` generated scenes, `checks` realism checks per pass.
pub fn run(
    scenes: usize,
    checks: usize,
    threads: usize,
    progress: &dyn Progress,
) -> Result<BenchReport, BenchError> {
    let thresholds = RealismThresholds::default();
    progress.start("preparing scenes", scenes as u64);
    let mut jobs = Vec::new();
    let mut render_secs = 0.0;
    let mut size = (0, 0);
    for seed in 0..scenes as u64 {
        let scene = sim::generate(&SceneConfig::default().seed(1000 + seed).object_count(5))?;
        let renderer = Renderer::new(&scene.table, &scene.objects)?;
        let t = Instant::now();
        let _ = renderer.render(&scene.camera);
        render_secs += t.elapsed().as_secs_f64();
        size = (
            scene.camera.intrinsics.width,
            scene.camera.intrinsics.height,
        );
        for ins in &scene.instructions {
            if let Ok(g) = language::ground(&scene, &ins.text) {
                if let Ok(p) = RegionSampler::default()
                    .seed(seed)
                    .sample(&scene, &g, &mut ())
                {
                    jobs.push(Job {
                        scene: scene.clone(),
                        movable_id: g.movable_id,
                        pose: p.world_from_object,
                    });
                }
            }
        }
        progress.advance(1);
    }
    progress.finish();
    if jobs.is_empty() {
        return Err(BenchError::NoPlacements);
    }
    let pick = |i: usize| &jobs[i % jobs.len()];

    progress.start("1 thread", checks as u64);
    let t = Instant::now();
    let mut realistic = 0usize;
    for i in 0..checks {
        realistic += run_job(pick(i), &thresholds) as usize;
        progress.advance(1);
    }
    let single = checks as f64 / t.elapsed().as_secs_f64();
    progress.finish();

    progress.start(&format!("{threads} threads"), checks as u64);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let t = Instant::now();
    crossbeam::scope(|s| {
        for _ in 0..threads {
            s.spawn(|_| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= checks {
                    break;
                }
                run_job(pick(i), &thresholds);
                progress.advance(1);
            });
        }
    })
    .map_err(|_| BenchError::ThreadPanicked)?;
    let parallel = checks as f64 / t.elapsed().as_secs_f64();
    progress.finish();

    Ok(BenchReport {
        render_width: size.0,
        render_height: size.1,
        render_ms_mean: render_secs * 1e3 / scenes as f64,
        checks,
        single_core_checks_per_sec: single,
        threads,
        parallel_checks_per_sec: parallel,
        realistic_fraction: realistic as f64 / checks as f64,
    })
}

/// One instance of the generation workload, as exported to the PyBullet peer.
#[derive(serde::Serialize)]
struct WorkloadJob {
    table_size_m: [f32; 2],
    objects: Vec<WorkloadObject>,
    movable_id: u16,
    goal: crate::geometry::PoseJson,
    camera: WorkloadCamera,
}

#[derive(serde::Serialize)]
struct WorkloadObject {
    id: u16,
    shape: crate::assets::Shape,
    start: crate::geometry::PoseJson,
}

#[derive(serde::Serialize)]
struct WorkloadCamera {
    width: u32,
    height: u32,
    fy: f32,
    world_from_camera: crate::geometry::PoseJson,
}

/// Figures of the generation benchmark.
#[derive(Debug, Clone)]
pub struct GenBenchReport {
    pub instances: usize,
    /// Full generation (scene, instruction, sampling, physics, render, clouds), valid instances per second on one core.
    pub full_per_sec_per_core: f64,
    /// The physics-and-render workload alone (settle initial scene, render, settle check), per second on one core.
    pub workload_per_sec: f64,
    /// Where a workload instance's time goes (ms): settle of the dropped scene, render
    /// (rasterised), settle check of the goal.
    pub workload_ms: [f64; 3],
    /// The same scenes rendered by the reference per-pixel ray cast (ms per frame).
    pub ray_cast_render_ms: f64,
    /// The instances' image size (pixels).
    pub image_size: (u32, u32),
    /// The same workload in PyBullet, per second on one core.
    pub pybullet_per_sec: Option<f64>,
    /// How many goal placements PyBullet found realistic (all of them passed rapier's check).
    pub pybullet_realistic: Option<u64>,
    pub pybullet_note: Option<String>,
}

impl std::fmt::Display for GenBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        writeln!(
            f,
            "generation, full pipeline:     {:.1} valid instances/s/core ({} instances, 1 thread)",
            self.full_per_sec_per_core, self.instances
        )?;
        writeln!(
            f,
            "workload (settle, render, check) in sport-viz/rapier: {:.1} instances/s",
            self.workload_per_sec
        )?;
        let [settle, render, check] = self.workload_ms;
        writeln!(
            f,
            "  per instance: settle {settle:.2} ms, render {render:.2} ms ({}x{}, rasterised; the per-pixel ray cast takes {:.2} ms, {:.1}x), settle check {check:.2} ms",
            self.image_size.0,
            self.image_size.1,
            self.ray_cast_render_ms,
            self.ray_cast_render_ms / render.max(1e-9),
        )?;
        match (self.pybullet_per_sec, &self.pybullet_note) {
            (Some(pb), _) => write!(
                f,
                "same workload in PyBullet 3.2.7:                       {:.1} instances/s  -> sport-viz is {:.2}x PyBullet\n(PyBullet agrees that {}/{} goal placements are at rest with nothing displaced)",
                pb,
                self.workload_per_sec / pb,
                self.pybullet_realistic.unwrap_or(0),
                self.instances
            ),
            (None, Some(note)) => write!(f, "PyBullet peer not run: {note}"),
            (None, None) => write!(f, "PyBullet peer not run"),
        }
    }
}

/// Generates `n` valid instances (timed, one thread), then times the physics-and-render
/// workload of those instances in sport-viz and, when `python` is given, in PyBullet.
pub fn run_generation(
    n: usize,
    python: Option<(&std::path::Path, &std::path::Path)>,
    progress: &dyn Progress,
) -> Result<GenBenchReport, BenchError> {
    use crate::datagen::{self, GenConfig};
    use crate::geometry::{pose_to_xyzw, Vec3};
    let cfg = GenConfig {
        seed: 4242,
        ..Default::default()
    };
    progress.start("generating", n as u64);
    let t = Instant::now();
    let mut instances = Vec::with_capacity(n);
    for i in 0..n as u64 {
        instances.push(datagen::generate_instance(&cfg, i).0?);
        progress.advance(1);
    }
    let full = n as f64 / t.elapsed().as_secs_f64();
    progress.finish();

    // The workload: from the settled poses lifted 5 mm (as objects are dropped), settle,
    // render depth and mask, then the settle check of the goal placement.
    let lift =
        |p: &Pose3| Pose3::from_parts(p.translation + Vec3::new(0.0, 0.0, 0.005), p.rotation);
    let thresholds = RealismThresholds::default();
    let (mut settle_secs, mut render_secs, mut check_secs, mut ray_cast_secs) =
        (0.0, 0.0, 0.0, 0.0);
    let t = Instant::now();
    for inst in &instances {
        let t_phase = Instant::now();
        let mut objects = inst.scene.objects.clone();
        for o in &mut objects {
            o.world_from_object = lift(&o.world_from_object);
        }
        crate::sim::settle_in_place(&inst.scene.table, &mut objects)?;
        settle_secs += t_phase.elapsed().as_secs_f64();
        let t_phase = Instant::now();
        let renderer = Renderer::new(&inst.scene.table, &objects)?;
        let _ = renderer.render(&inst.scene.camera);
        render_secs += t_phase.elapsed().as_secs_f64();
        let t_phase = Instant::now();
        let movable = inst
            .scene
            .object(inst.meta.movable_id)
            .ok_or(BenchError::Inconsistent(
                "a generated instance lost its movable object",
            ))?;
        let others = BodySpec::all_except(&inst.scene.objects, movable.id);
        check_placement(
            &inst.scene.table,
            &others,
            &BodySpec::at(movable, inst.goal),
            &thresholds,
            &mut (),
        )?;
        check_secs += t_phase.elapsed().as_secs_f64();
    }
    let workload = n as f64 / t.elapsed().as_secs_f64();
    // The reference ray-cast renderer on the same scenes, outside the workload.
    for inst in &instances {
        let t_phase = Instant::now();
        let renderer = Renderer::new(&inst.scene.table, &inst.scene.objects)?;
        let _ = renderer.render_ray_cast(&inst.scene.camera);
        ray_cast_secs += t_phase.elapsed().as_secs_f64();
    }
    let per_ms = |secs: f64| secs * 1e3 / n as f64;

    let (mut pybullet_per_sec, mut pybullet_realistic, mut pybullet_note) = (None, None, None);
    if let Some((python, script)) = python {
        let jobs: Vec<WorkloadJob> = instances
            .iter()
            .map(|inst| WorkloadJob {
                table_size_m: inst.scene.table.size_m,
                objects: inst
                    .scene
                    .objects
                    .iter()
                    .map(|o| WorkloadObject {
                        id: o.id,
                        // Both engines simulate the same collision shapes (library meshes' proxies).
                        shape: match &o.shape {
                            crate::assets::Shape::Asset { asset_id } => {
                                crate::assets::registry::find(asset_id)
                                    .map(|a| a.proxy.clone())
                                    .unwrap_or_else(|| o.shape.clone())
                            }
                            other => other.clone(),
                        },
                        start: pose_to_xyzw(&lift(&o.world_from_object)),
                    })
                    .collect(),
                movable_id: inst.meta.movable_id,
                goal: pose_to_xyzw(&inst.goal),
                camera: WorkloadCamera {
                    width: inst.scene.camera.intrinsics.width,
                    height: inst.scene.camera.intrinsics.height,
                    fy: inst.scene.camera.intrinsics.fy,
                    world_from_camera: pose_to_xyzw(&inst.scene.camera.world_from_camera),
                },
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("sport-viz-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let jobs_path = dir.join("jobs.json");
        std::fs::write(&jobs_path, serde_json::to_vec(&jobs)?)?;
        let out = std::process::Command::new(python)
            .arg(script)
            .arg(&jobs_path)
            .output()
            .map_err(|e| BenchError::Peer(format!("cannot run {}: {e}", python.display())))?;
        let _ = std::fs::remove_dir_all(&dir);
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout)
                .map_err(|e| BenchError::Peer(format!("PyBullet peer printed no JSON: {e}")))?;
            let secs = v["seconds"]
                .as_f64()
                .ok_or_else(|| BenchError::Peer("PyBullet peer printed no 'seconds'".into()))?;
            pybullet_per_sec = Some(n as f64 / secs);
            pybullet_realistic = v["realistic"].as_u64();
        } else {
            let err = String::from_utf8_lossy(&out.stderr);
            pybullet_note = Some(if err.contains("No module named 'pybullet'") {
                "pybullet is not installed in the venv: run bash .ci/setup".to_string()
            } else {
                format!(
                    "the PyBullet peer failed: {}",
                    err.lines().last().unwrap_or("")
                )
            });
        }
    }
    Ok(GenBenchReport {
        instances: n,
        full_per_sec_per_core: full,
        workload_per_sec: workload,
        workload_ms: [per_ms(settle_secs), per_ms(render_secs), per_ms(check_secs)],
        ray_cast_render_ms: per_ms(ray_cast_secs),
        image_size: instances
            .first()
            .map(|i| {
                (
                    i.scene.camera.intrinsics.width,
                    i.scene.camera.intrinsics.height,
                )
            })
            .unwrap_or_default(),
        pybullet_per_sec,
        pybullet_realistic,
        pybullet_note,
    })
}

/// The fast solvers `bench --diffusion` times against DDPM: the DDIM 20 and the
/// DPM-Solver++ step counts of Table 1 (chosen on the dev seed 99: 10 and 4 steps were within
/// 0.3 points of DDPM there).
pub const FAST_SOLVERS: [(crate::sampler::diffusion::Solver, usize); 3] = [
    (crate::sampler::diffusion::Solver::Ddim, 20),
    (crate::sampler::diffusion::Solver::DpmSolver, 10),
    (crate::sampler::diffusion::Solver::DpmSolver, 4),
];

/// The bundled demo scene, its command grounded, and every object's cloud with its role: what
/// the diffusion benchmarks feed a sampler.
struct DemoInputs {
    scene: crate::scene::Scene,
    command: &'static str,
    grounded: crate::language::GroundedCommand,
    clouds: Vec<crate::cloud::ObjectCloud>,
}

fn demo_inputs() -> Result<DemoInputs, BenchError> {
    let scene = crate::scene::read_scene(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/demo.mcap"),
    )?;
    let command = "put the orange can on the blue plate";
    let grounded = language::ground(&scene, command)?;
    let ids: Vec<u16> = scene.objects.iter().map(|o| o.id).collect();
    let clouds = crate::cloud::ObjectCloud::with_roles(
        crate::cloud::object_clouds(
            &scene.camera,
            scene.images.as_ref(),
            &ids,
            crate::cloud::DEFAULT_POINTS_PER_OBJECT,
        )?,
        &grounded,
    );
    Ok(DemoInputs {
        scene,
        command,
        grounded,
        clouds,
    })
}

/// The evaluation instance whose placement [`blocked_placement`] times: (seed, index) of the
/// test split, the one the regression test
/// `eval::a_placement_whose_every_sample_is_blocked_is_moved_sideways_not_taken_as_drawn` pins
/// (with the committed model none of the product's 24 candidates passes the observed checks).
pub const BLOCKED_INSTANCE: (u64, u64) = (98, 54);

/// What the product's sideways moves of blocked candidates cost where they run: one placement
/// timed with the product default and with `nudge_m` and `seek_room_m` 0, interleaved, one core (medians, ms).
#[derive(Debug, Clone)]
pub struct BlockedBenchReport {
    pub seed: u64,
    pub index: u64,
    pub command: String,
    pub repeats: usize,
    /// Candidates drawn without the moves (24 when every batch was blocked).
    pub drawn: usize,
    /// How far the product default moved its goal (None: not moved).
    pub nudge_m: Option<f32>,
    pub with_moves_ms: f64,
    pub without_moves_ms: f64,
    /// The selection's part of each (rapier checks, hidden-space probes, moves): with, without.
    pub select_ms: (f64, f64),
}

impl std::fmt::Display for BlockedBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let product = DiffusionOptions::product();
        let blocked = self.drawn >= product.samples * (1 + product.redraws);
        writeln!(
            f,
            "a blocked placement (test split, seed {}, instance {}: \"{}\"; {} candidates drawn{}), product default, 1 core, median of {}:",
            self.seed,
            self.index,
            self.command,
            self.drawn,
            if blocked { ", none passed" } else { ": not blocked with this model" },
            self.repeats
        )?;
        writeln!(
            f,
            "  with the sideways moves {:.1} ms (goal {}; selection {:.1} ms), without (--nudge-mm 0 --seek-room-mm 0) {:.1} ms (selection {:.1} ms): the moves cost {:.1} ms ({:.2}x)",
            self.with_moves_ms,
            match self.nudge_m {
                Some(m) => format!("moved {:.0} mm", m * 1e3),
                None => "not moved".to_string(),
            },
            self.select_ms.0,
            self.without_moves_ms,
            self.select_ms.1,
            self.with_moves_ms - self.without_moves_ms,
            self.with_moves_ms / self.without_moves_ms.max(1e-9)
        )
    }
}

/// Times [`BLOCKED_INSTANCE`]'s placement with the product default, with and without the
/// sideways moves, as evaluation runs it (its scene, parse, clouds, observed scene and sampler
/// seed; no observer, one core).
pub fn blocked_placement(
    model_dir: &std::path::Path,
    repeats: usize,
    progress: &dyn Progress,
) -> Result<BlockedBenchReport, BenchError> {
    use crate::sampler::diffusion::DiffusionSampler;
    use crate::sampler::GoalSampler;
    let repeats = repeats.max(1);
    let (seed, index) = BLOCKED_INSTANCE;
    let gen = crate::datagen::GenConfig {
        split: crate::assets::Split::Test,
        seed,
        ..Default::default()
    };
    let inst = crate::datagen::generate_instance(&gen, index).0?;
    let command = inst.meta.instruction.clone();
    let grounded = language::ground(&inst.scene, &command)?;
    let clouds = crate::pipeline::clouds_with_roles(
        &inst.scene,
        &grounded,
        crate::cloud::DEFAULT_POINTS_PER_OBJECT,
    )?;
    let observed = crate::cloud::observed::observed_scene(
        &inst.scene,
        &clouds,
        crate::cloud::observed::ObjectFrames::Observed,
    );
    let product = DiffusionOptions {
        verify_threads: 1,
        ..DiffusionOptions::product()
    };
    let arms = [
        product,
        DiffusionOptions {
            nudge_m: 0.0,
            seek_room_m: 0.0,
            ..product
        },
    ];
    let mut s = DiffusionSampler::load(model_dir)?;
    let (mut total, mut select) = ([vec![], vec![]], [vec![], vec![]]);
    let (mut drawn, mut nudge_m) = (0, None);
    progress.start("blocked placement", ((repeats + 1) * arms.len()) as u64);
    // One untimed round first (ONNX Runtime sizes its buffers), then the arms in turn.
    for r in 0..=repeats {
        for (a, options) in arms.iter().enumerate() {
            s = s.options(*options)?;
            s.set_seed(crate::eval::instance_seed(seed, index));
            let t0 = Instant::now();
            let placement = s.sample(&observed, &command, &grounded, &clouds, &mut ())?;
            let elapsed_ms = t0.elapsed().as_secs_f64() * 1e3;
            if a == 0 {
                nudge_m = placement.nudge_m;
            } else {
                drawn = placement.candidates_tried;
            }
            if r > 0 {
                total[a].push(elapsed_ms);
                select[a].push(s.last_timings.select_secs * 1e3);
            }
            progress.advance(1);
        }
    }
    progress.finish();
    let [with_total, without_total] = total;
    let [with_select, without_select] = select;
    Ok(BlockedBenchReport {
        seed,
        index,
        command,
        repeats,
        drawn,
        nudge_m,
        with_moves_ms: median(with_total),
        without_moves_ms: median(without_total),
        select_ms: (median(with_select), median(without_select)),
    })
}

/// A served model's cost per denoising step against an ONNX folder's, measured in one run on
/// the demo scene (batch 1, every step of T, `repeats` samples each; medians).
#[derive(Debug, Clone)]
pub struct ServedBenchReport {
    pub url: String,
    pub steps: usize,
    pub repeats: usize,
    /// Per step, ms: the ONNX denoiser; the served call (wall); the server's own compute.
    pub onnx_step_ms: f64,
    pub served_step_ms: f64,
    pub server_compute_ms: f64,
}

impl ServedBenchReport {
    /// What the transport adds per step (served wall minus the server's compute), ms.
    pub fn transport_ms(&self) -> f64 {
        self.served_step_ms - self.server_compute_ms
    }
}

impl std::fmt::Display for ServedBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "served model {} vs ONNX, demo scene, batch 1, {} steps x {} samples (medians):",
            self.url, self.steps, self.repeats
        )?;
        writeln!(
            f,
            "  ONNX denoiser step        {:8.3} ms",
            self.onnx_step_ms
        )?;
        writeln!(
            f,
            "  served step (wall)        {:8.3} ms",
            self.served_step_ms
        )?;
        writeln!(
            f,
            "  server's own compute      {:8.3} ms",
            self.server_compute_ms
        )?;
        writeln!(
            f,
            "  transport per step        {:8.3} ms (target < 0.5 ms)",
            self.transport_ms()
        )
    }
}

/// Times [`ServedBenchReport`]'s figures.
pub fn served_overhead(
    onnx_dir: &std::path::Path,
    url: &str,
    repeats: usize,
) -> Result<ServedBenchReport, BenchError> {
    use crate::model::ddpm::{sample_with_noise, RngNoise};
    use crate::model::sport::ScenePredictor;
    use crate::sampler::diffusion::DiffusionSampler;
    use rand::SeedableRng;
    let repeats = repeats.max(1);
    let DemoInputs {
        scene,
        command,
        clouds,
        ..
    } = demo_inputs()?;
    let per_step = |model: &std::path::Path| -> Result<(f64, f64, usize), BenchError> {
        let mut s = DiffusionSampler::load(model)?;
        let inputs = s.inputs(&scene, command, &clouds)?;
        let schedule = s.model.meta.schedule.clone();
        let encoded = s.model.encode(&inputs)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (mut wall, mut compute) = (vec![], vec![]);
        // One sample first, untimed: a PyTorch server's first calls are its slowest.
        for k in 0..=repeats {
            let before = s.model.served_compute().unwrap_or((0.0, 0));
            let t0 = Instant::now();
            let mut p = ScenePredictor {
                model: &mut s.model,
                inputs: &inputs,
                encoded: &encoded,
            };
            sample_with_noise(&schedule, &mut p, 1, &mut RngNoise(&mut rng), &mut ())?;
            let secs = t0.elapsed().as_secs_f64();
            let after = s.model.served_compute().unwrap_or((0.0, 0));
            if k > 0 {
                let steps = schedule.steps() as f64;
                wall.push(secs * 1e3 / steps);
                compute.push((after.0 - before.0) * 1e3 / steps);
            }
        }
        Ok((median(wall), median(compute), schedule.steps()))
    };
    let (onnx_step_ms, _, steps) = per_step(onnx_dir)?;
    let (served_step_ms, server_compute_ms, _) = per_step(std::path::Path::new(url))?;
    Ok(ServedBenchReport {
        url: url.to_string(),
        steps,
        repeats,
        onnx_step_ms,
        served_step_ms,
        server_compute_ms,
    })
}

/// Latency of the learned sampler on the bundled demo scene, single-threaded ONNX Runtime.
#[derive(Debug, Clone)]
pub struct DiffusionBenchReport {
    pub steps: usize,
    pub repeats: usize,
    pub text_ms: f64,
    /// The text encoder run back to back (warm CPU caches): what a loop of it alone measures.
    pub text_warm_ms: f64,
    pub encoder_ms: f64,
    /// One full sample at batch 1: text encoding + encoder + every denoiser step (median).
    pub sample_ms: f64,
    /// (batch, full-sample wall time in ms, samples per second).
    pub batches: Vec<(usize, f64, f64)>,
    /// (scenes, samples per scene, wall time in ms, samples per second): several scenes per call.
    pub multi_scene: Option<(usize, usize, f64, f64)>,
    /// DDIM on the same model, measured in the same run: (steps, one full sample at batch 1 in
    /// ms, median).
    pub ddim: (usize, f64),
    /// Whole placements through the product's own path (`GoalSampler::sample`: text, scene
    /// encoder, every step with physics guidance, selection and its rapier checks), one core,
    /// no observer, same run: the sampler rows of Table 1.
    pub placements: Vec<PlacementTiming>,
    /// The fast solvers each placement was also timed with: (solver, steps).
    pub fast: Vec<(crate::sampler::diffusion::Solver, usize)>,
}

/// One placement configuration timed with 200-step DDPM and with each fast solver (medians, ms).
#[derive(Debug, Clone)]
pub struct PlacementTiming {
    pub samples: usize,
    pub select: &'static str,
    pub guidance: f32,
    pub ddpm_ms: f64,
    /// One per [`DiffusionBenchReport::fast`] solver.
    pub fast_ms: Vec<f64>,
    /// The same command placed again right after (text states from the cache): DDPM first,
    /// then each fast solver.
    pub cached_ms: Vec<f64>,
    /// The parts of each placement (DDPM first, then each fast solver), measured inside it
    /// ([`crate::sampler::diffusion::SampleTimings`]): text, scene encoder, denoising steps,
    /// selection (ms, medians; they need not add up to the median total exactly).
    pub parts_ms: Vec<[f64; 4]>,
}

impl std::fmt::Display for DiffusionBenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // What no solver can remove: the encoders run once per placement whatever the steps.
        let fixed_ms = self.text_ms + self.encoder_ms;
        writeln!(
            f,
            "diffusion sampler ({} steps, 1 core, median of {}): text encoder {:.2} ms, scene encoder {:.2} ms, one full sample at batch 1 {:.1} ms",
            self.steps, self.repeats, self.text_ms, self.encoder_ms, self.sample_ms
        )?;
        writeln!(
            f,
            "  (the text encoder alone, back to back with warm CPU caches: {:.2} ms; every figure below is measured inside whole samples or placements)",
            self.text_warm_ms
        )?;
        for (b, ms, per_s) in &self.batches {
            writeln!(
                f,
                "  batch {b:>3}: {ms:8.1} ms per full sample of the batch, {per_s:7.1} samples/s"
            )?;
        }
        writeln!(
            f,
            "  DDIM {} steps (same model, eta 0): one full sample at batch 1 {:.1} ms, {:.1}x faster than {}-step DDPM (the denoising alone {:.1}x)",
            self.ddim.0,
            self.ddim.1,
            self.sample_ms / self.ddim.1.max(1e-9),
            self.steps,
            (self.sample_ms - fixed_ms) / (self.ddim.1 - fixed_ms).max(1e-9)
        )?;
        if let Some((scenes, k, ms, per_s)) = self.multi_scene {
            writeln!(
                f,
                "  {scenes} scenes x {k} samples per denoiser call: {ms:8.1} ms, {per_s:7.1} samples/s"
            )?;
        }
        writeln!(
            f,
            "whole placements of a new command (text, scene encoder, steps, guidance, selection; 1 core, no observer, median of {}, all rows interleaved after one warm-up round):",
            self.repeats
        )?;
        let names: Vec<String> = std::iter::once(format!("{}-step DDPM", self.steps))
            .chain(
                self.fast
                    .iter()
                    .map(|(solver, steps)| format!("{} {steps} steps", solver.as_str())),
            )
            .collect();
        for p in &self.placements {
            write!(
                f,
                "  K = {} ({}), guidance {}: {} {:7.1} ms",
                p.samples, p.select, p.guidance, names[0], p.ddpm_ms,
            )?;
            for (name, ms) in names[1..].iter().zip(&p.fast_ms) {
                write!(
                    f,
                    "; {name} {ms:6.1} ms ({:.1}x faster)",
                    p.ddpm_ms / ms.max(1e-9)
                )?;
            }
            writeln!(f)?;
            for (name, [text, enc, denoise, select]) in names.iter().zip(&p.parts_ms) {
                writeln!(
                    f,
                    "      {name:<22} text {text:5.2} ms, scene encoder {enc:5.2} ms, steps {denoise:7.1} ms, selection {select:6.1} ms"
                )?;
            }
            write!(f, "      the same command again (text cached):")?;
            for (name, ms) in names.iter().zip(&p.cached_ms) {
                write!(f, " {name} {ms:.1} ms;")?;
            }
            writeln!(f)?;
        }
        if let Some(p) = self
            .placements
            .iter()
            .find(|p| p.samples == 1 && p.guidance > 0.0)
        {
            // What no solver can remove, measured inside the same placements.
            let fixed_ms = p.parts_ms[0][0] + p.parts_ms[0][1];
            writeln!(
                f,
                "  bound for one sample: the text and scene encoders ({fixed_ms:.1} ms inside the DDPM placement) are paid once per new command, so no solver makes it more than {:.1}x faster",
                p.ddpm_ms / fixed_ms.max(1e-9)
            )?;
        }
        Ok(())
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Wall time (ms) of one full sample of `batch`: text encoder, scene encoder, then DDPM, or
/// DDIM over `ddim` timesteps.
fn timed_sample(
    s: &mut crate::sampler::diffusion::DiffusionSampler,
    inputs: &crate::model::sport::SceneInputs,
    command: &str,
    batch: usize,
    ddim: Option<&[usize]>,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<f64, BenchError> {
    use crate::model::ddpm::{sample_ddim, sample_with_noise, RngNoise};
    let schedule = s.model.meta.schedule.clone();
    let t0 = Instant::now();
    let _ = s.text.encode_uncached(command)?;
    let encoded = s.model.encode(inputs)?;
    let mut p = crate::model::sport::ScenePredictor {
        model: &mut s.model,
        inputs,
        encoded: &encoded,
    };
    match ddim {
        None => sample_with_noise(&schedule, &mut p, batch, &mut RngNoise(rng), &mut ()),
        Some(ts) => sample_ddim(
            &schedule,
            &mut p,
            batch,
            ts,
            0.0,
            &mut RngNoise(rng),
            &mut (),
        ),
    }?;
    Ok(t0.elapsed().as_secs_f64() * 1e3)
}

pub fn diffusion_latency(
    model_dir: &std::path::Path,
    repeats: usize,
    batches: &[usize],
    progress: &dyn Progress,
) -> Result<DiffusionBenchReport, BenchError> {
    use crate::model::ddpm::{sample_with_noise, RngNoise};
    use crate::model::sport::ScenePredictor;
    use crate::sampler::diffusion::DiffusionSampler;
    use rand::SeedableRng;
    let repeats = repeats.max(1);
    let DemoInputs {
        scene,
        command,
        grounded,
        clouds,
    } = demo_inputs()?;
    let mut s = DiffusionSampler::load(model_dir)?;
    let inputs = s.inputs(&scene, command, &clouds)?;
    let schedule = s.model.meta.schedule.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let (mut text, mut enc, mut full) = (vec![], vec![], vec![]);
    progress.start("diffusion", (repeats * (1 + batches.len())) as u64);
    for _ in 0..repeats {
        let t0 = Instant::now();
        let _ = s.text.encode_uncached(command)?;
        text.push(ms(t0));
        let t1 = Instant::now();
        let encoded = s.model.encode(&inputs)?;
        enc.push(ms(t1));
        let mut p = ScenePredictor {
            model: &mut s.model,
            inputs: &inputs,
            encoded: &encoded,
        };
        sample_with_noise(&schedule, &mut p, 1, &mut RngNoise(&mut rng), &mut ())?;
        full.push(ms(t0));
        progress.advance(1);
    }
    // The text encoder back to back (its weights stay in the CPU caches), to show what a
    // figure measured that way leaves out: inside a placement it runs after other work.
    let mut text_warm = vec![];
    for _ in 0..repeats {
        let t0 = Instant::now();
        let _ = s.text.encode_uncached(command)?;
        text_warm.push(ms(t0));
    }
    // DDIM: interleaved with nothing else, same inputs, same repeats.
    let ddim_steps = 20.min(schedule.steps());
    let ts = crate::model::ddpm::strided_timesteps(schedule.steps(), ddim_steps);
    let mut ddim = vec![];
    for _ in 0..repeats {
        ddim.push(timed_sample(
            &mut s,
            &inputs,
            command,
            1,
            Some(&ts),
            &mut rng,
        )?);
    }
    let mut rows = vec![];
    for &b in batches {
        let mut times = vec![];
        for _ in 0..repeats {
            times.push(timed_sample(&mut s, &inputs, command, b, None, &mut rng)?);
            progress.advance(1);
        }
        let m = median(times);
        rows.push((b, m, b as f64 / (m / 1e3)));
    }
    // Several scenes per denoiser call (the demo scene and its twin with another command).
    let other = s.inputs(
        &scene,
        "place the orange can to the left of the blue plate",
        &clouds,
    )?;
    let (scenes_n, k) = (4usize, 8usize);
    let mut times = vec![];
    for _ in 0..repeats {
        let t0 = Instant::now();
        let all: Vec<&crate::model::sport::SceneInputs> = (0..scenes_n)
            .map(|i| if i % 2 == 0 { &inputs } else { &other })
            .collect();
        let encs = all
            .iter()
            .map(|i| s.model.encode(i))
            .collect::<Result<Vec<_>, _>>()?;
        let mut p = crate::model::sport::MultiScenePredictor {
            model: &mut s.model,
            scenes: all.iter().copied().zip(encs.iter()).collect(),
            samples: vec![k; scenes_n],
        };
        sample_with_noise(
            &schedule,
            &mut p,
            scenes_n * k,
            &mut RngNoise(&mut rng),
            &mut (),
        )?;
        times.push(ms(t0));
    }
    let m = median(times);
    // Whole placements: what `sport-viz SCENE --cmd ... [--steps 20] [--samples 8 --select
    // physics]` does between loading and recording.
    use crate::sampler::diffusion::{Selection, Solver};
    use crate::sampler::GoalSampler;
    let fast: Vec<(Solver, usize)> = FAST_SOLVERS
        .iter()
        .map(|&(solver, n)| (solver, n.min(schedule.steps())))
        .collect();
    let guidance = s.guidance();
    // The sampler rows of Table 1, each with DDPM and with every fast solver. Every
    // configuration runs once untimed (ONNX Runtime sizes its buffers on a new batch), then
    // the timed repeats go round all configurations in turn, so drift and cache warmth fall
    // on every row alike. Each timed placement is of a new command (text cache emptied) and is
    // followed by the same command again (text from the cache).
    let sampler_rows = [
        (1usize, Selection::Penetration, 0.0f32),
        (1, Selection::Penetration, guidance),
        (8, Selection::Physics, guidance),
        (8, Selection::Full, guidance),
    ];
    let solvers: Vec<(Solver, usize)> = std::iter::once((Solver::Ddim, schedule.steps()))
        .chain(fast.iter().copied())
        .collect();
    let configs: Vec<(usize, usize)> = (0..sampler_rows.len())
        .flat_map(|r| (0..solvers.len()).map(move |v| (r, v)))
        .collect();
    let mut new_times = vec![vec![]; configs.len()];
    let mut cached_times = vec![vec![]; configs.len()];
    let mut parts = vec![vec![]; configs.len()];
    for r in 0..=repeats {
        for (c, &(row, solver)) in configs.iter().enumerate() {
            let (k, select, g) = sampler_rows[row];
            let (solver, steps) = solvers[solver];
            let options = DiffusionOptions {
                samples: k,
                steps: Some(steps),
                solver,
                select,
                guidance: Some(g),
                verify_threads: 1,
                // As the product selects: physics-verified rows check the hidden space too.
                avoid_hidden: DiffusionOptions::product().avoid_hidden,
                prefer_room_m: DiffusionOptions::product().prefer_room_m,
                planar_on_table: DiffusionOptions::product().planar_on_table,
                object_clearance_m: DiffusionOptions::product().object_clearance_m,
                nudge_m: DiffusionOptions::product().nudge_m,
                seek_room_m: DiffusionOptions::product().seek_room_m,
                ..DiffusionOptions::default()
            };
            s = s.options(options)?;
            let place = |s: &mut DiffusionSampler| -> Result<f64, BenchError> {
                s.set_seed(r as u64);
                let t0 = Instant::now();
                // As the pipeline does: the sampler works on the observed scene.
                let observed = crate::cloud::observed::observed_scene(
                    &scene,
                    &clouds,
                    crate::cloud::observed::ObjectFrames::Observed,
                );
                s.sample(&observed, command, &grounded, &clouds, &mut ())?;
                Ok(ms(t0))
            };
            s.text.clear_cache();
            let new = place(&mut s)?;
            let t = s.last_timings;
            let cached = place(&mut s)?;
            if r == 0 {
                continue; // the warm-up round
            }
            new_times[c].push(new);
            cached_times[c].push(cached);
            parts[c].push([
                t.text_secs * 1e3,
                t.scene_encoder_secs * 1e3,
                t.denoise_secs * 1e3,
                t.select_secs * 1e3,
            ]);
        }
    }
    let median_parts = |v: &[[f64; 4]]| -> [f64; 4] {
        std::array::from_fn(|i| median(v.iter().map(|p| p[i]).collect()))
    };
    // `configs` is row-major: a row's solvers are one contiguous run.
    let per_row = solvers.len();
    let placements = (0..sampler_rows.len())
        .map(|row| {
            let (k, select, g) = sampler_rows[row];
            let range = row * per_row..(row + 1) * per_row;
            let medians = |v: &[Vec<f64>]| -> Vec<f64> {
                v[range.clone()].iter().cloned().map(median).collect()
            };
            let all = medians(&new_times);
            PlacementTiming {
                samples: k,
                select: select.as_str(),
                guidance: g,
                ddpm_ms: all[0],
                fast_ms: all[1..].to_vec(),
                cached_ms: medians(&cached_times),
                parts_ms: parts[range.clone()]
                    .iter()
                    .map(|p| median_parts(p))
                    .collect(),
            }
        })
        .collect();
    progress.finish();
    Ok(DiffusionBenchReport {
        placements,
        fast,
        multi_scene: Some((scenes_n, k, m, (scenes_n * k) as f64 / (m / 1e3))),
        ddim: (ddim_steps, median(ddim)),
        steps: schedule.steps(),
        repeats,
        text_ms: median(text),
        text_warm_ms: median(text_warm),
        encoder_ms: median(enc),
        sample_ms: median(full),
        batches: rows,
    })
}
