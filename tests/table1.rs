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

#[test]
fn every_table1_report_says_how_it_was_made() {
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
    for f in files {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join(&f)).unwrap()).unwrap();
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
