//! Table 1 in README.md and the model card is generated from the committed reports: a figure
//! there that disagrees with its report fails here.

use std::path::Path;

#[test]
fn readme_and_model_card_tables_match_the_committed_reports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if let Err(e) = sport_viz::eval::table1::update(root, true) {
        panic!("{e}");
    }
}

/// Every report the manifest names (its rows and both sides of its deltas), by file name.
fn table1_reports() -> Vec<(String, serde_json::Value)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("reports/table1");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("table.json")).unwrap()).unwrap();
    let mut files: Vec<String> = manifest["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["report"].as_str().unwrap().to_string())
        .collect();
    for d in manifest["deltas"].as_array().unwrap() {
        files.push(d["with"].as_str().unwrap().to_string());
        files.push(d["without"].as_str().unwrap().to_string());
    }
    files
        .into_iter()
        .map(|f| {
            let v = serde_json::from_slice(&std::fs::read(dir.join(&f)).unwrap()).unwrap();
            (f, v)
        })
        .collect()
}

#[test]
fn every_table1_report_says_how_it_was_made() {
    for (f, v) in table1_reports() {
        let command = v["command"].as_str().unwrap_or_default();
        assert!(command.starts_with("sport-viz eval"), "{f}: {command}");
        for key in [
            "seed",
            "date",
            "masks",
            "geometry",
            "frames",
            "parse",
            "categories",
            "text",
            "select",
        ] {
            assert!(!v[key].is_null(), "{f} lacks {key}");
        }
        // The seed reported on is the one fixed before measuring, never the dev seed.
        assert_ne!(v["seed"], 99, "{f} was measured on the dev seed");
        let n = v["overall"]["overall"]["n"].as_u64().unwrap();
        assert_eq!(v["results"].as_array().unwrap().len() as u64, n, "{f}");
    }
}

/// Regression: when the product's default sampler changed (2026-12-21: 8 samples of 10-step
/// DPM-Solver++, physics selection), commands recorded under the former default (one 200-step
/// DDPM sample) would have run another sampler. Every report's command, read with today's
/// defaults, must give the sampler settings the report says it ran.
#[test]
fn every_table1_command_reproduces_its_sampler_settings_today() {
    use sport_viz::sampler::diffusion::{
        PRODUCT_NUDGE_M, PRODUCT_REDRAWS, PRODUCT_SAMPLES, PRODUCT_SEEK_ROOM_M, PRODUCT_STEPS,
    };
    const TRAINED_STEPS: u64 = 200;
    for (f, v) in table1_reports() {
        if v["sampler"] != "diffusion" {
            continue;
        }
        let command = v["command"].as_str().unwrap();
        let words: Vec<&str> = command.split_whitespace().collect();
        let flag = |name: &str| {
            words
                .windows(2)
                .find(|w| w[0] == name)
                .map(|w| w[1].to_string())
        };
        let samples = flag("--samples").map_or(PRODUCT_SAMPLES as u64, |s| s.parse().unwrap());
        let given_steps = flag("--steps").map(|s| s.parse::<u64>().unwrap());
        let steps = given_steps.unwrap_or(PRODUCT_STEPS as u64);
        let solver = flag("--solver").unwrap_or_else(|| {
            if given_steps.is_some() {
                "ddim"
            } else {
                "dpm-solver"
            }
            .to_string()
        });
        let select = flag("--select").unwrap_or_else(|| "physics".to_string());
        assert_eq!(v["samples"].as_u64(), Some(samples), "{f}: {command}");
        let reported_steps = v["steps"].as_u64().unwrap_or(TRAINED_STEPS);
        assert_eq!(reported_steps, steps, "{f}: {command}");
        if steps < TRAINED_STEPS {
            assert_eq!(
                v["solver"].as_str(),
                Some(solver.as_str()),
                "{f}: {command}"
            );
        }
        if samples > 1 {
            assert_eq!(
                v["select"].as_str(),
                Some(select.as_str()),
                "{f}: {command}"
            );
        }
        // Redraws: the product's with several samples, none with one (a report from before
        // redraws existed drew none).
        let redraws = flag("--redraws").map_or(
            if samples > 1 {
                PRODUCT_REDRAWS as u64
            } else {
                0
            },
            |s| s.parse().unwrap(),
        );
        assert_eq!(
            v["redraws"].as_u64().unwrap_or(0),
            redraws,
            "{f}: {command}"
        );
        // Sideways moves of blocked candidates: likewise (a report from before they existed
        // moved none, so with several samples it must be measured again).
        let nudge_m = flag("--nudge-mm")
            .map_or(if samples > 1 { PRODUCT_NUDGE_M } else { 0.0 }, |s| {
                s.parse::<f32>().unwrap() * 1e-3
            });
        let reported = v["nudge_m"].as_f64().unwrap_or(0.0) as f32;
        assert!(
            (reported - nudge_m).abs() < 1e-6,
            "{f}: {command}: moved up to {reported} m, the command says {nudge_m} m"
        );
        // Room sought for a chosen candidate: likewise (reports before it moved none).
        let seek_room_m = flag("--seek-room-mm").map_or(
            if samples > 1 {
                PRODUCT_SEEK_ROOM_M
            } else {
                0.0
            },
            |s| s.parse::<f32>().unwrap() * 1e-3,
        );
        let reported = v["seek_room_m"].as_f64().unwrap_or(0.0) as f32;
        assert!(
            (reported - seek_room_m).abs() < 1e-6,
            "{f}: {command}: sought {reported} m of room, the command says {seek_room_m} m"
        );
    }
}

/// Regression: the reports measured before the outcome rule of 2026-12-22 (a failure is "wrong
/// region" only when neither the sampled nor the settled pose is in the region; otherwise the
/// realism check it broke names it) still said `wrong_region` for 32 of the SPORT* protocol's
/// unstable placements whose sample was in the region, and README quoted those counts. Every
/// committed report's outcomes must follow today's rule, which its own per-instance flags decide.
#[test]
fn every_table1_report_names_its_failures_by_todays_rule() {
    for (f, v) in table1_reports() {
        for r in v["results"].as_array().unwrap() {
            let outcome = r["outcome"].as_str().unwrap_or_default();
            let flag = |k: &str| r[k].as_bool().unwrap_or(false);
            assert_eq!(outcome == "success", flag("success"), "{f}: {r}");
            if matches!(outcome, "collision" | "unstable" | "others_displaced") {
                assert!(!flag("realistic"), "{f}: {r}");
                assert!(
                    flag("pose_accurate") || flag("sampled_pose_accurate"),
                    "{f}: a placement outside the region before and after the settle is wrong region: {r}"
                );
            }
            if outcome == "wrong_region" {
                assert!(
                    !flag("pose_accurate") && !flag("sampled_pose_accurate"),
                    "{f}: a failure whose sampled or settled pose is in the region is named by the realism check it broke: {r}"
                );
            }
        }
    }
}
