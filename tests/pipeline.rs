//! The whole run (ground, segment, sample, check) on simulated scenes, without a viewer.

use sport_viz::language::Role;
use sport_viz::physics::{BodyState, SettleObserver};
use sport_viz::pipeline::{run, RunObserver, RunOptions};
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
    fn on_clouds(&mut self, clouds: &[sport_viz::cloud::ObjectCloud]) {
        self.clouds = clouds
            .iter()
            .map(|c| (c.id, c.role, c.points.len()))
            .collect();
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
    let (mut total, mut runs, mut accurate, mut sampled, mut realistic) = (0, 0, 0, 0, 0);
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
            sampled += report.sampled_pose_accurate() as usize;
            realistic += report.realism.realistic as usize;
        }
    }
    println!("{runs}/{total} feasible, {sampled} in the region as sampled, {accurate} once settled, {realistic} realistic");
    assert!(
        runs * 2 >= total,
        "most example instructions have room: {runs}/{total}"
    );
    assert_eq!(seen.len(), 6, "all six relations exercised: {seen:?}");
    // The sampler returns poses inside the region of the *observed* scene (hulls of partial
    // clouds, frames at the middle of each seen footprint), so most are inside the true region
    // too (57 of 62 when written; with the clouds' mean as frames it was about 84%).
    assert!(
        sampled * 100 >= runs * 88,
        "{sampled}/{runs} in the true region"
    );
    assert!(
        accurate * 100 >= runs * 88,
        "{accurate}/{runs} once settled"
    );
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

/// The region baseline's pose, raised by `lift_m`, recording the scene it was handed: pins the
/// judge and what a sampler sees.
struct Probe {
    lift_m: f32,
    seen: Option<sport_viz::scene::Scene>,
}

impl sport_viz::sampler::GoalSampler for Probe {
    fn name(&self) -> &'static str {
        "probe"
    }
    fn set_seed(&mut self, _: u64) {}
    fn sample(
        &mut self,
        scene: &sport_viz::scene::Scene,
        _command: &str,
        cmd: &sport_viz::language::GroundedCommand,
        _clouds: &[sport_viz::cloud::ObjectCloud],
        observer: &mut dyn SamplerObserver,
    ) -> Result<sport_viz::sampler::Placement, sport_viz::sampler::SamplerError> {
        self.seen = Some(scene.clone());
        let mut p = sport_viz::sampler::RegionSampler::default().sample(scene, cmd, observer)?;
        p.world_from_object.translation.z += self.lift_m;
        Ok(p)
    }
}

/// Pose accuracy is the paper's: the relation of the final poses, after the settle. An object
/// released 3 cm above its reference's top is not "on top of" it where it was sampled, but is
/// once it has landed there.
#[test]
fn pose_accuracy_is_judged_after_the_settle_not_at_the_sampled_pose() {
    let mut checked = 0;
    for seed in 0..40 {
        let scene = generate(
            &SceneConfig::default()
                .seed(seed)
                .object_count(3)
                .image_size(160, 120),
        )
        .unwrap();
        for ins in scene
            .instructions
            .iter()
            .filter(|i| i.relation == sport_viz::relation::Relation::OnTopOf)
        {
            let known = sport_viz::language::GroundedCommand::known(
                ins.movable_id,
                &ins.reference_ids,
                ins.relation,
            );
            let opts = RunOptions {
                geometry: sport_viz::pipeline::SamplingGeometry::Truth,
                ..RunOptions::default().seeded(seed)
            };
            let Ok(report) = sport_viz::pipeline::run_grounded(
                &scene,
                &ins.text,
                Some(&known),
                &opts,
                &mut Probe {
                    lift_m: 0.03,
                    seen: None,
                },
                &mut (),
            ) else {
                continue;
            };
            assert!(
                !report.sampled_pose_accurate(),
                "3 cm above the top is not resting on it"
            );
            assert!(!report.verdict.holds);
            assert_eq!(report.pose_accurate(), report.settled_verdict.holds);
            if report.settled_verdict.holds {
                checked += 1;
            }
        }
        if checked >= 2 {
            break;
        }
    }
    assert!(
        checked >= 2,
        "dropped objects that landed on their reference: {checked}"
    );
}

/// The sampler never sees the judge's shapes: it gets the hulls of the segmented clouds (with
/// the scene's frames, or frames of their own), and only the generator's Truth geometry hands it
/// the simulator's objects. The goal found in an observed frame is applied to the real object.
#[test]
fn samplers_see_the_observed_scene_not_the_true_shapes() {
    use sport_viz::cloud::observed::ObjectFrames;
    use sport_viz::pipeline::{run_grounded, SamplingGeometry};
    let scene = generate(
        &SceneConfig::default()
            .seed(4)
            .object_count(4)
            .image_size(160, 120),
    )
    .unwrap();
    let ins = &scene.instructions[0];
    let known = sport_viz::language::GroundedCommand::known(
        ins.movable_id,
        &ins.reference_ids,
        ins.relation,
    );
    for (geometry, frames) in [
        (SamplingGeometry::Observed, ObjectFrames::Scene),
        (SamplingGeometry::Observed, ObjectFrames::Observed),
        (SamplingGeometry::Truth, ObjectFrames::Scene),
    ] {
        let opts = RunOptions {
            geometry,
            frames,
            ..RunOptions::default().seeded(1)
        };
        let mut w = Probe {
            lift_m: 0.0,
            seen: None,
        };
        let report = run_grounded(&scene, &ins.text, Some(&known), &opts, &mut w, &mut ()).unwrap();
        let seen = w.seen.unwrap();
        assert_eq!(seen.objects.len(), scene.objects.len());
        for (s, t) in seen.objects.iter().zip(&scene.objects) {
            assert_eq!(
                (s.id, &s.label, &s.color_name),
                (t.id, &t.label, &t.color_name)
            );
            match geometry {
                SamplingGeometry::Observed => {
                    assert!(s.asset_id.starts_with("observed/"), "{}", s.asset_id);
                    assert!(matches!(s.shape, sport_viz::assets::Shape::Mesh { .. }));
                    assert_ne!(s.shape, t.shape);
                    // The hull of what the camera saw is no larger than the object, give or
                    // take the base it is extended down to.
                    let (a, b) = (
                        s.mesh.world_aabb(&s.world_from_object),
                        t.mesh.world_aabb(&t.world_from_object),
                    );
                    assert!(a.size().z <= b.size().z + 0.01, "{a:?} vs {b:?}");
                }
                SamplingGeometry::Truth => assert_eq!(s, t),
            }
            match frames {
                ObjectFrames::Scene => assert_eq!(s.world_from_object, t.world_from_object),
                ObjectFrames::Observed => {
                    assert_eq!(
                        s.world_from_object.rotation,
                        sport_viz::geometry::Quat::IDENTITY
                    );
                    assert_eq!(s.world_from_object.translation.z, 0.0);
                }
            }
        }
        // The goal is a pose of the real object, upright as the region sampler made it.
        let g = report.goal_pose;
        assert!(g.translation.is_finite());
    }
}

/// Regression: the summary said "realistic NO" with penetration, drift and others-moved all
/// fine; the reason (the turn) was only in the recording. Every failing check is on the line.
#[test]
fn the_summary_line_names_every_failing_realism_check() {
    use sport_viz::pipeline::{summary, SamplerKind};
    let mut seen = 0;
    for seed in 0..40u64 {
        let scene = generate(
            &SceneConfig::default()
                .seed(seed)
                .object_count(4)
                .image_size(160, 120),
        )
        .unwrap();
        let Some(ins) = scene.instructions.first() else {
            continue;
        };
        let opts = RunOptions {
            sampler: SamplerKind::Random,
            ..RunOptions::default().seeded(seed)
        };
        let Ok(report) = run(&scene, &ins.text, &opts, &mut ()) else {
            continue;
        };
        let text = summary(&scene, &report);
        let line = text.lines().find(|l| l.starts_with("physics:")).unwrap();
        if report.realism.realistic {
            assert!(line.starts_with("physics:   realistic yes ("), "{line}");
            continue;
        }
        seen += 1;
        for f in report.realism.failures() {
            assert!(line.contains(&f), "{f:?} missing from {line:?}");
        }
        assert!(line.starts_with("physics:   realistic NO: "), "{line}");
        assert!(line.contains("turn "), "{line}");
    }
    assert!(seen >= 3, "only {seen} unrealistic random placements");
}
