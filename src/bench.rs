//! The `sport-viz bench` figures: scene render time, and settle-check (physical-realism check)
//! throughput on one core and on all cores.

use crate::geometry::Pose3;
use crate::language;
use crate::physics::{check_placement, BodySpec, RealismThresholds};
use crate::render::Renderer;
use crate::sampler::RegionSampler;
use crate::scene::Scene;
use crate::sim::{self, SceneConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

/// One prepared realism check: a scene and a placement that passed the region sampler.
struct Job {
    scene: Scene,
    movable_id: u16,
    pose: Pose3,
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>18} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_message(what.to_string());
    pb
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
            "scene render ({}x{}, ray cast): {:.2} ms per frame",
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
pub fn run(scenes: usize, checks: usize, threads: usize) -> Result<BenchReport, String> {
    let thresholds = RealismThresholds::default();
    let pb = bar(scenes as u64, "preparing scenes");
    let mut jobs = Vec::new();
    let mut render_secs = 0.0;
    let mut size = (0, 0);
    for seed in 0..scenes as u64 {
        let scene = sim::generate(&SceneConfig::default().seed(1000 + seed).object_count(5))
            .map_err(|e| e.to_string())?;
        let renderer = Renderer::new(&scene.table, &scene.objects).map_err(|e| e.to_string())?;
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
        pb.inc(1);
    }
    pb.finish_and_clear();
    if jobs.is_empty() {
        return Err("no placements to check: the region sampler found none".into());
    }
    let pick = |i: usize| &jobs[i % jobs.len()];

    let pb = bar(checks as u64, "1 thread");
    let t = Instant::now();
    let mut realistic = 0usize;
    for i in 0..checks {
        realistic += run_job(pick(i), &thresholds) as usize;
        pb.inc(1);
    }
    let single = checks as f64 / t.elapsed().as_secs_f64();
    pb.finish_and_clear();

    let pb = bar(checks as u64, &format!("{threads} threads"));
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
                pb.inc(1);
            });
        }
    })
    .map_err(|_| "a benchmark thread panicked".to_string())?;
    let parallel = checks as f64 / t.elapsed().as_secs_f64();
    pb.finish_and_clear();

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
