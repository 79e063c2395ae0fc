//! The whole run (ground, segment, sample, check) on simulated scenes, without a viewer.

use sport_viz::physics::{BodyState, SettleObserver};
use sport_viz::pipeline::{run, Role, RunObserver, RunOptions};
use sport_viz::relation::Region;
use sport_viz::sampler::{Candidate, SamplerObserver};
use sport_viz::sim::{generate, SceneConfig};

#[derive(Default)]
struct Counting {
    scenes: usize,
    clouds: Vec<(u16, Role, usize)>,
    regions: usize,
    candidates: usize,
    steps: usize,
    reports: usize,
}

impl SamplerObserver for Counting {
    fn on_region(&mut self, _: &Region) {
        self.regions += 1;
    }
    fn on_candidate(&mut self, _: &Candidate) {
        self.candidates += 1;
    }
}
impl SettleObserver for Counting {
    fn on_step(&mut self, _: usize, _: f32, _: &[BodyState]) {
        self.steps += 1;
    }
}
impl RunObserver for Counting {
    fn on_scene(&mut self, _: &sport_viz::scene::Scene) {
        self.scenes += 1;
    }
    fn on_clouds(&mut self, clouds: &[(u16, Role, Vec<sport_viz::geometry::Vec3>)]) {
        self.clouds = clouds.iter().map(|(id, r, p)| (*id, *r, p.len())).collect();
    }
    fn on_report(&mut self, _: &sport_viz::scene::Scene, _: &sport_viz::pipeline::RunReport) {
        self.reports += 1;
    }
}

#[test]
fn every_stage_reports_to_the_observer() {
    let scene = generate(
        &SceneConfig::default()
            .seed(6)
            .object_count(4)
            .image_size(160, 120),
    )
    .unwrap();
    // "put the yellow bowl on top of the green block" has no room; this one does.
    let ins = scene
        .instructions
        .iter()
        .find(|i| i.text == "put the orange can in front of the blue plate")
        .unwrap();
    let mut obs = Counting::default();
    let report = run(&scene, &ins.text, &RunOptions::default(), &mut obs).unwrap();
    assert_eq!((obs.scenes, obs.regions, obs.reports), (1, 1, 1));
    assert_eq!(obs.candidates, report.candidates_tried);
    assert_eq!(
        obs.steps,
        report.realism.settle.steps + 1,
        "step 0 plus every simulated step"
    );
    assert_eq!(obs.clouds.len(), 4);
    assert!(obs
        .clouds
        .iter()
        .all(|c| c.2 == sport_viz::cloud::DEFAULT_POINTS_PER_OBJECT));
    assert_eq!(
        obs.clouds.iter().filter(|c| c.1 == Role::Movable).count(),
        1
    );
    // Ground truth stored with the instruction agrees with the parser's grounding.
    assert_eq!(report.grounded.movable_id, ins.movable_id);
    assert_eq!(report.grounded.reference_ids, ins.reference_ids);
}

#[test]
fn region_baseline_places_correctly_across_relations_and_scenes() {
    let (mut total, mut runs, mut accurate, mut realistic) = (0, 0, 0, 0);
    let mut seen = std::collections::BTreeSet::new();
    for seed in 20..32 {
        let scene = generate(
            &SceneConfig::default()
                .seed(seed)
                .object_count(4)
                .image_size(160, 120),
        )
        .unwrap();
        for ins in &scene.instructions {
            total += 1;
            // Some instructions are infeasible (no room in the region): that is a clear error.
            let Ok(report) = run(
                &scene,
                &ins.text,
                &RunOptions::default().seeded(seed),
                &mut (),
            ) else {
                continue;
            };
            runs += 1;
            seen.insert(ins.relation);
            accurate += report.pose_accurate() as usize;
            realistic += report.realism.realistic as usize;
        }
    }
    println!("{runs}/{total} feasible, {realistic} realistic");
    assert!(
        runs * 2 >= total,
        "most example instructions have room: {runs}/{total}"
    );
    assert_eq!(seen.len(), 6, "all six relations exercised: {seen:?}");
    // The sampler only returns poses inside the region: pose accuracy is by construction.
    assert_eq!(accurate, runs);
    // Physics must agree for most of them (upright, collision-free, resting poses).
    assert!(realistic * 10 >= runs * 8, "{realistic}/{runs} realistic");
}

#[test]
fn same_seed_same_run() {
    let scene = generate(
        &SceneConfig::default()
            .seed(3)
            .object_count(4)
            .image_size(96, 72),
    )
    .unwrap();
    let text = &scene
        .instructions
        .iter()
        .find(|i| run(&scene, &i.text, &RunOptions::default(), &mut ()).is_ok())
        .unwrap()
        .text;
    let a = run(&scene, text, &RunOptions::default().seeded(5), &mut ()).unwrap();
    let b = run(&scene, text, &RunOptions::default().seeded(5), &mut ()).unwrap();
    assert_eq!(a.goal_pose, b.goal_pose);
    assert_eq!(a.realism, b.realism);
}
