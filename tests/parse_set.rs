//! The hand-written instruction set (`tests/data/instructions.tsv`): written apart from the
//! generator's grammar, in the ways different people phrase the six relations. The parser must
//! get at least 95% exactly right and never be confidently wrong (an uncertain parse, which the
//! CLI turns into exit 2 with the readings listed, is not wrong).

use crate::common;

use sport_viz::assets::Shape;
use sport_viz::language::{ground, LanguageError};
use sport_viz::scene::Scene;

/// A desk: a red mug, a blue bowl, a white plate, an orange juice carton, a yellow popcorn bag,
/// a yellow cheese block, a red bag of spicy chips, a green water bottle.
fn desk_scene() -> Scene {
    let mut s = common::kitchen_scene();
    let cyl = |r: f32, h: f32| Shape::Cylinder {
        radius_m: r,
        height_m: h,
    };
    let bx = |x: f32, y: f32, z: f32| Shape::Box { size_m: [x, y, z] };
    s.objects = vec![
        common::object(
            1,
            "mug",
            &["cup", "coffee mug"],
            "red",
            Shape::Cup {
                radius_m: 0.04,
                height_m: 0.09,
            },
            -0.25,
            0.0,
        ),
        common::object(
            2,
            "bowl",
            &["dish bowl"],
            "blue",
            Shape::Bowl {
                radius_m: 0.08,
                height_m: 0.05,
            },
            0.0,
            0.0,
        ),
        common::object(
            3,
            "plate",
            &["dish"],
            "white",
            Shape::Plate {
                radius_m: 0.11,
                height_m: 0.02,
            },
            0.25,
            0.05,
        ),
        common::object(
            4,
            "juice",
            &["juice carton", "carton", "orange juice", "juice box"],
            "orange",
            bx(0.06, 0.06, 0.15),
            -0.2,
            0.2,
        ),
        common::object(
            5,
            "popcorn",
            &["popcorn bag", "bag of popcorn"],
            "yellow",
            bx(0.12, 0.05, 0.16),
            0.05,
            0.22,
        ),
        common::object(
            6,
            "cheese",
            &["cheese block", "block of cheese"],
            "yellow",
            bx(0.08, 0.05, 0.04),
            0.2,
            -0.15,
        ),
        common::object(
            7,
            "chips",
            &["spicy chips", "bag of chips", "crisps"],
            "red",
            bx(0.14, 0.05, 0.2),
            -0.05,
            -0.2,
        ),
        common::object(
            8,
            "bottle",
            &["water bottle"],
            "green",
            cyl(0.035, 0.22),
            0.3,
            0.2,
        ),
    ];
    s
}

struct Case {
    line: usize,
    text: String,
    movable: String,
    references: Vec<String>,
    relation: Option<String>,
}

fn cases(file: &str) -> Vec<Case> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty())
        .map(|(i, l)| {
            let f: Vec<&str> = l.split('\t').collect();
            assert_eq!(
                f.len(),
                4,
                "{file} line {}: expected 4 tab-separated fields: {l}",
                i + 1
            );
            Case {
                line: i + 1,
                text: f[0].to_string(),
                movable: f[1].to_string(),
                references: f[2]
                    .split(',')
                    .filter(|s| !s.is_empty())
                    .map(str::to_string)
                    .collect(),
                relation: (f[3] != "ambiguous").then(|| f[3].to_string()),
            }
        })
        .collect()
}

/// How the parser did on one set: exact parses (a refusal counts as exact where the set says
/// "ambiguous"), refusals of definite commands, and silent wrong parses (a run on other
/// objects or another relation than the writer meant, or a guess where it had to refuse).
struct Score {
    n: usize,
    exact: usize,
    not_parsed: Vec<String>,
    wrong: Vec<String>,
}

impl Score {
    fn percent(&self) -> f64 {
        100.0 * self.exact as f64 / self.n as f64
    }
}

fn score(file: &str) -> Score {
    let scene = desk_scene();
    let label = |id: u16| {
        scene
            .object(id)
            .map(|o| o.label.clone())
            .unwrap_or_default()
    };
    let cases = cases(file);
    let mut out = Score {
        n: cases.len(),
        exact: 0,
        not_parsed: Vec::new(),
        wrong: Vec::new(),
    };
    for c in &cases {
        match (ground(&scene, &c.text), &c.relation) {
            (Ok(g), Some(rel)) => {
                let mut refs: Vec<String> = g.reference_ids.iter().map(|i| label(*i)).collect();
                let mut want = c.references.clone();
                // "between A and B" is the same place as "between B and A".
                if rel == "between" {
                    refs.sort();
                    want.sort();
                }
                let got = (
                    label(g.movable_id),
                    refs,
                    g.parsed.relation.as_str().to_string(),
                );
                if got == (c.movable.clone(), want, rel.clone()) {
                    out.exact += 1;
                } else {
                    out.wrong.push(format!(
                        "line {}: \"{}\" -> {got:?} (confidence {:.2})",
                        c.line, c.text, g.confidence
                    ));
                }
            }
            (Ok(g), None) => out.wrong.push(format!(
                "line {}: \"{}\" should be refused, got {} {:?} {} (confidence {:.2})",
                c.line,
                c.text,
                label(g.movable_id),
                g.reference_ids,
                g.parsed.relation.as_str(),
                g.confidence
            )),
            (Err(e), None) => {
                out.exact += 1;
                // Where a reader of last resort (a sentence encoder) would be asked.
                if matches!(e, LanguageError::NoRelation(_)) {
                    eprintln!(
                        "no reading (refused, as it should be): line {}: {}",
                        c.line, c.text
                    );
                }
            }
            (Err(e), Some(_)) => out.not_parsed.push(format!(
                "line {}: \"{}\": {}",
                c.line,
                c.text,
                e.to_string().replace('\n', " | ")
            )),
        }
    }
    eprintln!(
        "{file}: {} of {} exact ({:.1}%), {} not parsed, {} silently wrong",
        out.exact,
        out.n,
        out.percent(),
        out.not_parsed.len(),
        out.wrong.len()
    );
    eprintln!("not parsed:\n{}", out.not_parsed.join("\n"));
    out
}

/// Asserts no silent wrong parse and at least `floor_percent` exact.
fn check(file: &str, min_cases: usize, floor_percent: f64) {
    let s = score(file);
    assert!(s.n >= min_cases, "{file}: {} instructions", s.n);
    assert!(
        s.wrong.is_empty(),
        "{file}: silently wrong:\n{}\n\nnot parsed:\n{}",
        s.wrong.join("\n"),
        s.not_parsed.join("\n")
    );
    assert!(
        s.percent() >= floor_percent,
        "{file}: {} of {} exact, below {floor_percent}%; not parsed:\n{}",
        s.exact,
        s.n,
        s.not_parsed.join("\n")
    );
}

#[test]
fn hand_written_instructions_parse_exactly_and_never_confidently_wrong() {
    check("instructions.tsv", 150, 95.0);
}

/// Blind set 1 (docs/how-it-decides.md, "Instructions": its first-run score and commits).
#[test]
fn blind_set_1_parses_without_a_silent_wrong_parse() {
    check("parse-blind-1.tsv", 190, 95.0);
}

/// Blind set 2, written after set 1's fixes (docs/how-it-decides.md: its first-run score).
#[test]
fn blind_set_2_parses_without_a_silent_wrong_parse() {
    check("parse-blind-2.tsv", 120, 97.0);
}

/// Blind set 3, written after set 2's fixes (docs/how-it-decides.md: its first-run score).
#[test]
fn blind_set_3_parses_without_a_silent_wrong_parse() {
    check("parse-blind-3.tsv", 85, 97.0);
}

#[test]
fn an_uncertain_parse_lists_its_readings() {
    let scene = desk_scene();
    let err = ground(&scene, "put the mug next to the bowl").unwrap_err();
    let LanguageError::Uncertain { readings, .. } = &err else {
        panic!("{err}")
    };
    assert!(
        readings.contains("left_of") && readings.contains("right_of"),
        "{readings}"
    );
}
