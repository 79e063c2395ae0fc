//! The object library: registry meshes at metric size, disjoint train/test splits by source,
//! and a clear error when the mesh packages are missing.

use crate::common;

use sport_viz::assets::{self, registry, Split};

#[test]
fn splits_are_disjoint_by_source_and_asset() {
    let train = assets::library(Split::Train).unwrap();
    let test = assets::library(Split::Test).unwrap();
    assert!(
        train.len() >= 15 && test.len() >= 30,
        "{} train, {} test kinds",
        train.len(),
        test.len()
    );
    for t in train {
        assert!(!test.iter().any(|s| s.asset_id == t.asset_id));
        assert!(
            t.asset_id.starts_with("proc/")
                || t.asset_id.starts_with("libero/turbosquid_objects/")
                || t.asset_id.starts_with("robosuite/")
                || t.asset_id.starts_with("pybullet/"),
            "{}",
            t.asset_id
        );
    }
    for t in test {
        assert!(
            t.asset_id.starts_with("libero/stable_scanned_objects/")
                || t.asset_id.starts_with("libero/stable_hope_objects/"),
            "{}",
            t.asset_id
        );
    }
    // Recoloured copies share meshes only within a source folder, so within a split.
    let reg = registry::registry().unwrap();
    for a in reg {
        for b in reg {
            if a.source.split() != b.source.split() {
                assert!(
                    a.mesh != b.mesh,
                    "{} and {} share a mesh across splits",
                    a.asset_id,
                    b.asset_id
                );
            }
        }
    }
}

#[test]
fn registry_meshes_are_metric_and_based_on_the_origin() {
    for a in registry::registry().unwrap() {
        let bb = a.mesh.aabb();
        let size = bb.size();
        assert!(
            size.min_element() >= 0.005 && size.max_element() <= 0.4,
            "{}: {size:?} m",
            a.asset_id
        );
        assert!(bb.min.z.abs() < 1e-5, "{} base at {}", a.asset_id, bb.min.z);
        assert!(
            bb.center().truncate().length() < 1e-4,
            "{} not centred",
            a.asset_id
        );
        assert!(!a.label.is_empty() && !a.color_name.is_empty());
        assert!(a.proxy.to_mesh().is_ok());
    }
    // Known real sizes: a HOPE milk carton stands about 14 cm tall (y-up scan turned z-up).
    let milk = registry::find("libero/stable_hope_objects/milk").unwrap();
    assert!(
        (milk.mesh.aabb().size().z - 0.143).abs() < 0.01,
        "{:?}",
        milk.mesh.aabb().size()
    );
}

#[test]
fn missing_mesh_packages_are_a_clear_error() {
    let out = common::sport_viz()
        .env("SPORT_VIZ_ASSETS", "/nonexistent/assets")
        .args(["objects", "list"])
        .output()
        .unwrap();
    let log = common::text(&out);
    assert!(
        log.contains("object meshes are not installed") && log.contains("bash .ci/setup"),
        "{log}"
    );
    let out = common::sport_viz()
        .env("SPORT_VIZ_ASSETS", "/nonexistent/assets")
        .args(["gen", "--split", "test", "--instances", "2", "--out"])
        .arg(common::tempdir().unwrap().path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", common::text(&out));
    assert!(common::text(&out).contains("object meshes are not installed"));
}

#[test]
fn test_split_instances_use_only_unseen_objects() {
    let dir = common::tempdir().unwrap();
    let cfg = sport_viz::datagen::GenConfig {
        split: Split::Test,
        seed: 1,
        points_per_object: 32,
        per_shard: 6,
        ..Default::default()
    };
    sport_viz::datagen::run(&cfg, 6, dir.path(), (0, 1), 2, &()).unwrap();
    let test_ids: Vec<&str> = assets::library(Split::Test)
        .unwrap()
        .iter()
        .map(|a| a.asset_id)
        .collect();
    for (_, shard) in sport_viz::datagen::read_dataset(dir.path()).unwrap() {
        for m in shard.instances {
            assert!(
                m.objects
                    .iter()
                    .all(|o| test_ids.contains(&o.asset_id.as_str())),
                "{:?}",
                m.objects
            );
        }
    }
}
