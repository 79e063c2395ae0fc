//! Dataset generation: determinism, resume, sharding across machines, the shard format as a
//! trainer reads it, and that every stored goal is valid.

use crate::common;

use sport_viz::datagen::{self, grammar::Phrasing, GenConfig};
use sport_viz::physics::{
    check_placement, collision_shape, BodySpec, Obstacles, RealismThresholds,
};
use sport_viz::relation::{evaluate, Body, Relation};
use sport_viz::sampler::{room_m, ROOM_GAP_CAP_M};
use std::path::Path;

fn cfg(seed: u64) -> GenConfig {
    GenConfig {
        seed,
        points_per_object: 64,
        per_shard: 6,
        ..Default::default()
    }
}

fn gen(cfg: &GenConfig, n: u64, dir: &Path, part: (usize, usize)) -> datagen::GenSummary {
    datagen::run(cfg, n, dir, part, 2, &()).unwrap()
}

/// The shard files of a dataset folder (a trainer may have left its text cache beside them).
fn bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_same_bytes_and_balanced_relations() {
    let (a, b) = (common::tempdir().unwrap(), common::tempdir().unwrap());
    let sa = gen(&cfg(7), 12, a.path(), (0, 1));
    gen(&cfg(7), 12, b.path(), (0, 1));
    assert_eq!(sa.shards_written, 2);
    assert_eq!(bytes(a.path()), bytes(b.path()));
    let mut per_relation = std::collections::BTreeMap::new();
    for (_, c) in datagen::read_dataset(a.path()).unwrap() {
        for m in c.instances {
            *per_relation.entry(m.relation).or_insert(0) += 1;
        }
    }
    assert_eq!(per_relation.len(), 6);
    assert!(per_relation.values().all(|&n| n == 2), "{per_relation:?}");
}

#[test]
fn resume_keeps_finished_shards_and_remakes_missing_ones() {
    let dir = common::tempdir().unwrap();
    gen(&cfg(3), 12, dir.path(), (0, 1));
    let before = bytes(dir.path());
    std::fs::remove_file(datagen::shard_path(dir.path(), 1)).unwrap();
    let again = gen(&cfg(3), 12, dir.path(), (0, 1));
    assert_eq!((again.shards_written, again.shards_skipped), (1, 1));
    assert_eq!(bytes(dir.path()), before);
    // A corrupt (truncated) shard is regenerated, not trusted.
    let p = datagen::shard_path(dir.path(), 0);
    let full = std::fs::read(&p).unwrap();
    std::fs::write(&p, &full[..full.len() / 2]).unwrap();
    assert_eq!(gen(&cfg(3), 12, dir.path(), (0, 1)).shards_written, 1);
    assert_eq!(bytes(dir.path()), before);
}

#[test]
fn machines_splitting_a_dataset_make_the_same_shards() {
    let (whole, parts) = (common::tempdir().unwrap(), common::tempdir().unwrap());
    gen(&cfg(5), 18, whole.path(), (0, 1));
    let p0 = gen(&cfg(5), 18, parts.path(), (0, 2));
    let p1 = gen(&cfg(5), 18, parts.path(), (1, 2));
    assert_eq!((p0.shards_written, p1.shards_written), (2, 1));
    assert_eq!(bytes(whole.path()), bytes(parts.path()));
    assert!(datagen::parse_shard_spec("2/2").is_err() && datagen::parse_shard_spec("x").is_err());
}

#[test]
fn every_stored_goal_satisfies_its_relation_and_passes_physics() {
    every_stored_goal_is_valid(cfg(11));
}

#[test]
fn every_roomiest_goal_satisfies_its_relation_and_passes_physics() {
    every_stored_goal_is_valid(GenConfig {
        roomiest_goal_of: 8,
        ..cfg(11)
    });
}

/// An instance's movable object and its references as bodies, from its true scene.
fn movable_and_references<'s>(
    scene: &'s sport_viz::scene::Scene,
    meta: &datagen::InstanceMeta,
) -> (&'s sport_viz::scene::SceneObject, Vec<Body<'s>>) {
    let refs = meta
        .reference_ids
        .iter()
        .map(|&id| scene.object(id).unwrap().body())
        .collect();
    (scene.object(meta.movable_id).unwrap(), refs)
}

/// The room ([`sport_viz::sampler::room_m`]) a stored goal leaves, from the true scene.
fn room_of_goal(
    scene: &sport_viz::scene::Scene,
    meta: &datagen::InstanceMeta,
    goal: &sport_viz::geometry::Pose3,
) -> f32 {
    let (movable, refs) = movable_and_references(scene, meta);
    let verdict = evaluate(
        meta.relation,
        &scene.camera.view_frame(),
        &movable.body_at(*goal),
        &refs,
    )
    .unwrap();
    let obstacles = Obstacles::new(
        &scene.table,
        &BodySpec::all_except(&scene.objects, movable.id),
    )
    .unwrap();
    let shape = collision_shape(movable.id, &movable.shape).unwrap();
    let support = meta.relation.support_among(&meta.reference_ids);
    let gap = obstacles.object_gap_except_m(shape.as_ref(), goal, ROOM_GAP_CAP_M, support);
    room_m(&verdict, gap)
}

#[test]
fn roomiest_goal_of_eight_leaves_more_room_than_the_first_valid_sample() {
    let first = cfg(13);
    let roomy = GenConfig {
        roomiest_goal_of: 8,
        ..cfg(13)
    };
    let (mut sum_first, mut sum_roomy, mut same_scene, mut not_less) = (0.0f32, 0.0f32, 0, 0);
    for i in 0..18 {
        let (Ok(a), _) = datagen::generate_instance(&first, i) else {
            continue;
        };
        let (Ok(b), _) = datagen::generate_instance(&roomy, i) else {
            continue;
        };
        let (ra, rb) = (
            room_of_goal(&a.scene, &a.meta, &a.goal),
            room_of_goal(&b.scene, &b.meta, &b.goal),
        );
        assert!(
            ra > 0.0 && rb > 0.0,
            "instance {i}: a stored goal is inside its region"
        );
        sum_first += ra;
        sum_roomy += rb;
        if a.meta.scene_seed == b.meta.scene_seed {
            same_scene += 1;
            // The same candidates are drawn: the roomiest of eight is never tighter than the first.
            not_less += (rb >= ra - 1e-5) as usize;
        }
    }
    assert!(
        same_scene >= 12,
        "most instances keep their scene: {same_scene} of 18"
    );
    assert_eq!(
        not_less, same_scene,
        "in the same scene the chosen goal is at least as roomy"
    );
    assert!(
        sum_roomy > sum_first * 1.3,
        "room {sum_roomy:.3} m (roomiest of 8) against {sum_first:.3} m (first valid sample)"
    );
}

#[test]
fn a_folder_made_with_another_goal_choice_is_remade_and_its_shards_say_which() {
    let dir = common::tempdir().unwrap();
    gen(&cfg(3), 6, dir.path(), (0, 1));
    let roomy = GenConfig {
        roomiest_goal_of: 8,
        ..cfg(3)
    };
    let again = gen(&roomy, 6, dir.path(), (0, 1));
    assert_eq!((again.shards_written, again.shards_skipped), (1, 0));
    let (_, shard) = datagen::read_dataset(dir.path()).unwrap().remove(0);
    assert_eq!(
        datagen::config_of_shard(&shard).unwrap().roomiest_goal_of,
        8
    );
    // A shard without the key (the default's, and every one before it existed) reads as the
    // first valid sample.
    let mut old = shard.clone();
    old.metadata.remove("roomiest_goal_of");
    assert_eq!(datagen::config_of_shard(&old).unwrap().roomiest_goal_of, 1);
}

fn every_stored_goal_is_valid(c: GenConfig) {
    let dir = common::tempdir().unwrap();
    gen(&c, 12, dir.path(), (0, 1));
    let thresholds = RealismThresholds::default();
    for (_, shard) in datagen::read_dataset(dir.path()).unwrap() {
        let goals = shard.tensors["goal_pose"].as_f32().unwrap();
        for (i, meta) in shard.instances.iter().enumerate() {
            let scene = datagen::instance_scene(&c, meta).unwrap();
            let g: [f32; 9] = goals[i * 9..i * 9 + 9].try_into().unwrap();
            let goal = sport_viz::geometry::pose_from_pose9(&g).unwrap();
            let (movable, refs) = movable_and_references(&scene, meta);
            let view = scene.camera.view_frame();
            let verdict = evaluate(meta.relation, &view, &movable.body_at(goal), &refs).unwrap();
            assert!(
                verdict.holds,
                "instance {} '{}': margin {}",
                meta.index, meta.instruction, verdict.margin_m
            );
            let others = BodySpec::all_except(&scene.objects, movable.id);
            let r = check_placement(
                &scene.table,
                &others,
                &BodySpec::at(movable, goal),
                &thresholds,
                &mut (),
            )
            .unwrap();
            assert!(r.realistic, "instance {}: {:?}", meta.index, r.failures());
            // The parser grounds the stored instruction to the stored ground truth.
            let g = sport_viz::language::ground(&scene, &meta.instruction).unwrap();
            assert_eq!(
                (g.movable_id, g.reference_ids, g.parsed.relation),
                (meta.movable_id, meta.reference_ids.clone(), meta.relation)
            );
        }
    }
}

#[test]
fn shard_read_back_matches_the_generated_instances() {
    let dir = common::tempdir().unwrap();
    let c = cfg(2);
    gen(&c, 6, dir.path(), (0, 1));
    let shard = datagen::read_shard(&datagen::shard_path(dir.path(), 0)).unwrap();
    let clouds = shard.tensors["clouds"].as_f32().unwrap();
    let types = &shard.tensors["object_type"].bytes;
    assert_eq!(
        shard.tensors["clouds"].shape,
        vec![6, datagen::MAX_OBJECTS, 64, 3]
    );
    for index in [0u64, 4] {
        let (inst, _) = datagen::generate_instance(&c, index);
        let inst = inst.unwrap();
        assert_eq!(shard.instances[index as usize], inst.meta);
        let o = datagen::MAX_OBJECTS;
        for (slot, c) in inst.clouds.iter().enumerate() {
            let (role, pts) = (&c.role, &c.points);
            let base = ((index as usize * o + slot) * 64) * 3;
            assert_eq!(&clouds[base..base + 3], &pts[0].to_array());
            let expected = match role {
                sport_viz::language::Role::Movable => 1,
                sport_viz::language::Role::Reference => 2,
                sport_viz::language::Role::Irrelevant => 3,
            };
            assert_eq!(types[index as usize * o + slot], expected);
        }
        // Empty slots are marked empty.
        assert!(
            types[index as usize * o + inst.clouds.len()..(index as usize + 1) * o]
                .iter()
                .all(|&t| t == 0)
        );
    }
}

#[test]
fn a_trainer_reads_shards_with_stock_safetensors() {
    let dir = common::tempdir().unwrap();
    gen(&cfg(4), 6, dir.path(), (0, 1));
    let path = datagen::shard_path(dir.path(), 0);
    let out = common::run_python("read_shard.py", &[&path]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "sport-viz-shard");
    assert_eq!(v["count"], 6);
    assert_eq!(v["shapes"]["clouds"], serde_json::json!([6, 6, 64, 3]));
    assert_eq!(v["dtypes"]["clouds"], "float32");
    assert_eq!(v["dtypes"]["object_type"], "uint8");
    assert_eq!(v["first_relation"], "left_of");
    let shard = datagen::read_shard(&path).unwrap();
    let goal = shard.tensors["goal_pose"].as_f32().unwrap();
    let py_goal: Vec<f32> = v["first_goal"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    assert_eq!(py_goal, goal[..9].to_vec());
    assert_eq!(
        v["first_instruction"],
        shard.instances[0].instruction.as_str()
    );
}

#[test]
fn held_out_phrasings_never_appear_in_training_instructions() {
    let (train, held) = (common::tempdir().unwrap(), common::tempdir().unwrap());
    gen(&cfg(9), 12, train.path(), (0, 1));
    gen(
        &GenConfig {
            phrasing: Phrasing::HeldOut,
            ..cfg(9)
        },
        12,
        held.path(),
        (0, 1),
    );
    let metas = |d: &Path| {
        datagen::read_dataset(d)
            .unwrap()
            .into_iter()
            .flat_map(|(_, c)| c.instances)
            .collect::<Vec<_>>()
    };
    for m in metas(train.path()) {
        assert!(m.template_id < 100, "{}", m.instruction);
        let lower = m.instruction.to_lowercase();
        for word in [
            "relocate",
            "shift",
            "transfer",
            "atop",
            "upon",
            "left hand side",
            "at the back of",
            "saucer",
            "next to",
            "closest to",
        ] {
            assert!(
                !lower.contains(word),
                "training instruction uses held-out '{word}': {}",
                m.instruction
            );
        }
    }
    let held_metas = metas(held.path());
    assert!(held_metas.iter().all(|m| m.template_id >= 100));
    assert!(held_metas
        .iter()
        .any(|m| m.relation == Relation::Between
            && m.instruction.to_lowercase().contains("in between")));
}

#[test]
fn dataset_show_rebuilds_an_instance_as_a_scene_with_its_goal() {
    let dir = common::tempdir().unwrap();
    gen(&cfg(6), 6, dir.path(), (0, 1));
    let (scene, meta, goal) = datagen::show_instance(dir.path(), 3).unwrap();
    assert_eq!(scene.instructions[0].text, meta.instruction);
    assert_eq!(
        scene.instructions[0].goal,
        Some(sport_viz::geometry::pose_to_xyzw(&goal))
    );
    assert!(matches!(
        datagen::show_instance(dir.path(), 99),
        Err(datagen::GenError::NoSuchInstance(99, 6))
    ));
}

/// The committed sample is exactly what this generator makes: catches accidental changes to
/// generation or the shard format. After an intended change, regenerate it with
/// `sport-viz gen --split train --instances 12 --per-shard 12 --seed 2026 --out scenes/dataset-sample`.
#[test]
fn committed_sample_matches_the_generator() {
    let dir = common::tempdir().unwrap();
    let c = GenConfig {
        seed: 2026,
        per_shard: 12,
        ..Default::default()
    };
    gen(&c, 12, dir.path(), (0, 1));
    let sample = common::repo().join("scenes/dataset-sample");
    assert!(
        bytes(dir.path()) == bytes(&sample),
        "scenes/dataset-sample is stale: regenerate it (see this test's doc)"
    );
}

/// `gen` killed (SIGKILL) at 20 random moments, resumed each time, ends with exactly the shards
/// an uninterrupted run writes, and leaves no temporary file; a second `gen` on a folder another
/// one is writing is refused.
#[test]
fn gen_killed_at_random_moments_resumes_to_the_same_bytes() {
    use rand::{Rng, SeedableRng};
    let args = |dir: &Path| -> Vec<String> {
        [
            "gen",
            "--split",
            "test",
            "--instances",
            "16",
            "--per-shard",
            "2",
            "--points",
            "32",
            "--threads",
            "1",
            "--seed",
            "21",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([dir.display().to_string()])
        .collect()
    };
    let (whole, killed) = (common::tempdir().unwrap(), common::tempdir().unwrap());
    let started = std::time::Instant::now();
    let out = common::sport_viz()
        .args(args(whole.path()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    let full_secs = started.elapsed().as_secs_f64();
    let spawn = || {
        common::sport_viz()
            .args(args(killed.path()))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut kills = 0;
    while kills < 20 {
        let mut child = spawn();
        std::thread::sleep(std::time::Duration::from_secs_f64(
            rng.random_range(0.0..full_secs * 0.8),
        ));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
    }
    // A second writer while one runs is refused.
    let mut running = spawn();
    // Once it holds the folder (after loading the object library).
    let lock = killed.path().join(".lock");
    let waited = std::time::Instant::now();
    let holds =
        |pid: u32| std::fs::read_to_string(&lock).is_ok_and(|s| s.trim() == pid.to_string());
    while !holds(running.id()) && waited.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = common::sport_viz()
        .args(args(killed.path()))
        .output()
        .unwrap();
    if running.try_wait().unwrap().is_none() {
        assert!(
            !second.status.success(),
            "a second gen on a locked folder ran"
        );
        assert!(
            common::text(&second).contains("being written by another sport-viz"),
            "{}",
            common::text(&second)
        );
    }
    assert!(running.wait().unwrap().success());
    // Resume to the end.
    let out = common::sport_viz()
        .args(args(killed.path()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", common::text(&out));
    assert_eq!(bytes(killed.path()), bytes(whole.path()));
    let leftovers: Vec<String> = std::fs::read_dir(killed.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && n != ".lock")
        .collect();
    assert!(leftovers.is_empty(), "left behind: {leftovers:?}");
}
