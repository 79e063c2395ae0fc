//! Instruction parsing and grounding.
//!
//! [`parse`] splits a free-form English command into the movable phrase, the reference
//! phrase(s) and the relation ("put the red mug to the left of the bowl"). [`ground`] resolves
//! each phrase to a scene object by label, category and synonyms, then colour and size words.
//! An unknown or ambiguous phrase is an error that lists the scene's objects.

use crate::relation::Relation;
use crate::scene::{Scene, SceneObject};

mod parse;
pub use parse::{readings, Reading, COMPETITOR_GAP, CONFIDENT_SCORE};

const DETERMINERS: &[&str] = &[
    "the", "a", "an", "that", "this", "those", "these", "one", "object", "thing", "item",
];
/// Nouns of a shape or a kind of packaging, which people use for any object of that look.
const SHAPE_NOUNS: &[&str] = &[
    "box",
    "boxes",
    "block",
    "cube",
    "package",
    "packet",
    "pack",
    "container",
    "carton",
    "tub",
    "tin",
];
const SIZE_SMALL: &[&str] = &["small", "smaller", "smallest", "little", "tiny"];
const SIZE_LARGE: &[&str] = &[
    "big", "bigger", "biggest", "large", "larger", "largest", "huge",
];
/// Superlatives over height and over position as the camera sees the table.
const PICK_WORDS: &[(&str, Pick)] = &[
    ("tall", Pick::Tallest),
    ("taller", Pick::Tallest),
    ("tallest", Pick::Tallest),
    ("highest", Pick::Tallest),
    ("short", Pick::Shortest),
    ("shorter", Pick::Shortest),
    ("shortest", Pick::Shortest),
    ("lowest", Pick::Shortest),
    ("left", Pick::Leftmost),
    ("leftmost", Pick::Leftmost),
    ("right", Pick::Rightmost),
    ("rightmost", Pick::Rightmost),
    ("nearest", Pick::Nearest),
    ("closest", Pick::Nearest),
    ("frontmost", Pick::Nearest),
    ("farthest", Pick::Farthest),
    ("furthest", Pick::Farthest),
    ("backmost", Pick::Farthest),
];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pick {
    Tallest,
    Shortest,
    Leftmost,
    Rightmost,
    Nearest,
    Farthest,
}

/// What a command asks for, before grounding.
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedCommand {
    pub movable: String,
    pub references: Vec<String>,
    pub relation: Relation,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LanguageError {
    #[error("the command is empty")]
    Empty,
    #[error("the command is {bytes} bytes long; an instruction is a sentence of at most {max} bytes (\"put the mug left of the bowl\")")]
    TooLong { bytes: usize, max: usize },
    #[error("no spatial relation found in \"{0}\"; say e.g. \"to the left of\", \"right of\", \"in front of\", \"behind\", \"on top of\" or \"between ... and ...\"")]
    NoRelation(String),
    #[error("no object to move found before \"{1}\" in \"{0}\"")]
    NoMovable(String, String),
    #[error("no reference object found after \"{1}\" in \"{0}\"")]
    NoReference(String, String),
    #[error("\"between\" needs two references joined by \"and\" (e.g. \"between the bowl and the can\") in \"{0}\"")]
    BetweenNeedsTwo(String),
    #[error("no object in the scene matches \"{phrase}\"; the scene has:\n{listing}")]
    Unknown { phrase: String, listing: String },
    #[error("\"{phrase}\" is ambiguous, it could be any of:\n{candidates}\nadd a colour or size word to pick one")]
    Ambiguous { phrase: String, candidates: String },
    #[error("\"{0}\" names the same object as the object to move")]
    SelfReference(String),
    #[error("the command can be read more than one way; say which (e.g. \"to the left of\" instead of \"next to\"):\n{readings}")]
    Uncertain { command: String, readings: String },
    #[error("\"{phrase}\" is {object}, a static obstacle in this scene (too large, not resting on the table, or only partly in view): it cannot be moved; pick another object to move")]
    FixedMovable { phrase: String, object: String },
}

/// The longest command read, in bytes: a placement instruction is one sentence (those of
/// tests/data, blind paraphrase sets included, are under 100 bytes), and a longer text is a mistake (a file passed as
/// `--cmd`), not something to parse for seconds and quote back in an error.
pub const MAX_COMMAND_BYTES: usize = 2048;

fn words(s: &str) -> Vec<String> {
    s.to_lowercase()
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(str::to_string)
        .collect()
}

/// The best reading of a command, before grounding: an error when there is none or when two
/// readings of different meaning are about as good (grounding may still tell them apart: use
/// [`ground`] where a scene is at hand).
pub fn parse(command: &str) -> Result<ParsedCommand, LanguageError> {
    let all = readings(command)?;
    let best = &all[0];
    let rival = all.iter().skip(1).find(|r| {
        (r.relation, &r.movable, &r.references) != (best.relation, &best.movable, &best.references)
    });
    if best.score < CONFIDENT_SCORE || rival.is_some_and(|r| best.score - r.score < COMPETITOR_GAP)
    {
        return Err(LanguageError::Uncertain {
            command: command.to_string(),
            readings: describe_readings(all.iter().map(|r| (r, None))),
        });
    }
    Ok(ParsedCommand {
        movable: best.movable.clone(),
        references: best.references.clone(),
        relation: best.relation,
    })
}

/// "- to the left of: movable 'the mug', reference 'the bowl' (score 0.40: ...)" per reading.
fn describe_readings<'a>(rs: impl Iterator<Item = (&'a Reading, Option<String>)>) -> String {
    rs.map(|(r, grounded)| {
        format!(
            "  - {} ({}): move \"{}\" with reference {} — score {:.2}, {}{}",
            r.relation.phrase(),
            r.relation.as_str(),
            r.movable,
            r.references
                .iter()
                .map(|x| format!("\"{x}\""))
                .collect::<Vec<_>>()
                .join(" and "),
            r.score,
            r.why,
            grounded.map(|g| format!("; {g}")).unwrap_or_default()
        )
    })
    .collect::<Vec<_>>()
    .join("\n")
}

fn content_words(phrase: &str) -> Vec<String> {
    words(phrase)
        .into_iter()
        .filter(|w| !DETERMINERS.contains(&w.as_str()))
        .collect()
}

/// Words inside noun phrases that name nothing ("bag of chips").
const NOUN_STOP: &[&str] = &["of", "with", "for", "some"];

/// The words that name an object of this kind (label, category, synonyms, word by word and whole).
fn names_object(o: &SceneObject, word: &str) -> bool {
    let singular = word.strip_suffix('s').unwrap_or(word);
    std::iter::once(&o.label)
        .chain(std::iter::once(&o.category))
        .chain(o.synonyms.iter())
        .flat_map(|n| words(n))
        .any(|n| n == word || n == singular)
}

/// The scene object a phrase refers to.
pub fn ground_phrase<'s>(scene: &'s Scene, phrase: &str) -> Result<&'s SceneObject, LanguageError> {
    // "the mug near the plate": of the objects the head names, the one nearest the anchor.
    let w = words(phrase);
    if let Some((at, len)) = ANCHOR_WORDS.iter().find_map(|a| {
        let aw: Vec<&str> = a.split(' ').collect();
        (1..w.len())
            .find(|&i| {
                i + aw.len() < w.len() && w[i..i + aw.len()].iter().zip(&aw).all(|(x, y)| x == y)
            })
            .map(|i| (i, aw.len()))
    }) {
        let head = w[..at].join(" ");
        let anchor = ground_phrase(scene, &w[at + len..].join(" "))?;
        let mut near: Vec<(&SceneObject, f32)> = head_candidates(scene, &head)?
            .into_iter()
            .filter(|o| o.id != anchor.id)
            .map(|o| {
                (
                    o,
                    (o.world_from_object.translation - anchor.world_from_object.translation)
                        .truncate()
                        .length(),
                )
            })
            .collect();
        near.sort_by(|a, b| a.1.total_cmp(&b.1));
        return match near.as_slice() {
            [] => Err(LanguageError::Unknown {
                phrase: phrase.to_string(),
                listing: scene.object_listing(),
            }),
            [(one, _)] => Ok(one),
            [(a, da), (b, db), ..] if db - da < ANCHOR_TIE_M => Err(LanguageError::Ambiguous {
                phrase: phrase.to_string(),
                candidates: format!("  - {}\n  - {}", a.display_name(), b.display_name()),
            }),
            [(one, _), ..] => Ok(one),
        };
    }
    let candidates = head_candidates(scene, phrase)?;
    match candidates.as_slice() {
        [] => Err(LanguageError::Unknown {
            phrase: phrase.to_string(),
            listing: scene.object_listing(),
        }),
        [one] => Ok(one),
        many => Err(LanguageError::Ambiguous {
            phrase: phrase.to_string(),
            candidates: many
                .iter()
                .map(|o| format!("  - {}", o.display_name()))
                .collect::<Vec<_>>()
                .join("\n"),
        }),
    }
}

/// Words that tie an object to a nearby one ("the cup near the plate").
pub const ANCHOR_WORDS: &[&str] = &["near", "beside", "next to", "closest to"];
/// Two candidates closer than this in distance to the anchor are a tie.
const ANCHOR_TIE_M: f32 = 0.01;

/// The objects a phrase without an anchor can mean (label, category, synonyms, colour, size).
fn head_candidates<'s>(
    scene: &'s Scene,
    phrase: &str,
) -> Result<Vec<&'s SceneObject>, LanguageError> {
    let content = content_words(phrase);
    let unknown = || LanguageError::Unknown {
        phrase: phrase.to_string(),
        listing: scene.object_listing(),
    };
    let colors: Vec<&String> = content
        .iter()
        .filter(|w| crate::assets::color_rgb(w).is_some() || w.as_str() == "gray")
        .collect();
    let small = content.iter().any(|w| SIZE_SMALL.contains(&w.as_str()));
    let large = content.iter().any(|w| SIZE_LARGE.contains(&w.as_str()));
    let pick_of = |w: &str| PICK_WORDS.iter().find(|(p, _)| *p == w).map(|(_, k)| *k);
    let pick = content.iter().find_map(|w| pick_of(w));
    let nouns: Vec<&String> = content
        .iter()
        .filter(|w| {
            !colors.contains(w)
                && !SIZE_SMALL.contains(&w.as_str())
                && !SIZE_LARGE.contains(&w.as_str())
                && pick_of(w).is_none()
        })
        .collect();
    // Of the objects the nouns name, those they name best: the whole noun phrase as a label or
    // synonym ("dish" for the plate, not the "dish bowl"), then the most noun words matched
    // ("bag of chips": chips, not the "bag of popcorn").
    let noun_phrase = nouns
        .iter()
        .map(|n| n.as_str())
        .collect::<Vec<_>>()
        .join(" ");
    let fit = |o: &SceneObject| -> usize {
        let whole = std::iter::once(&o.label)
            .chain(std::iter::once(&o.category))
            .chain(o.synonyms.iter())
            .any(|n| {
                n.to_lowercase() == noun_phrase || format!("{}s", n.to_lowercase()) == noun_phrase
            });
        let words = nouns
            .iter()
            .filter(|n| !NOUN_STOP.contains(&n.as_str()) && names_object(o, n))
            .count();
        usize::from(whole) * 100 + words
    };
    let best_fit = scene.objects.iter().map(fit).max().unwrap_or(0);
    let has_colours = |o: &&SceneObject| {
        colors
            .iter()
            .all(|c| o.color_name == **c || (c.as_str() == "gray" && o.color_name == "grey"))
    };
    let mut candidates: Vec<&SceneObject> = scene
        .objects
        .iter()
        .filter(|o| nouns.is_empty() || (best_fit > 0 && fit(o) == best_fit))
        .filter(has_colours)
        .collect();
    // "the small yellow box": a shape noun that names no object of that colour is a shape word
    // (the cheese block is the small yellow box; "box" names only the juice box).
    if candidates.is_empty()
        && !nouns.is_empty()
        && nouns.iter().all(|n| SHAPE_NOUNS.contains(&n.as_str()))
    {
        candidates = scene.objects.iter().filter(has_colours).collect();
    }
    if nouns.is_empty() && colors.is_empty() && pick.is_none() && !small && !large {
        return Err(unknown());
    }
    if let (Some(pick), true) = (pick, candidates.len() > 1) {
        let view = scene.camera.view_frame();
        let key = |o: &&SceneObject| -> f32 {
            let xy = o.world_from_object.translation.truncate();
            match pick {
                Pick::Tallest => -o.mesh.world_aabb(&o.world_from_object).max.z,
                Pick::Shortest => o.mesh.world_aabb(&o.world_from_object).max.z,
                Pick::Leftmost => xy.dot(view.right),
                Pick::Rightmost => -xy.dot(view.right),
                Pick::Nearest => xy.dot(view.forward),
                Pick::Farthest => -xy.dot(view.forward),
            }
        };
        candidates.sort_by(|a, b| key(a).total_cmp(&key(b)));
        candidates.truncate(1);
    }
    if candidates.len() > 1 && (small || large) {
        let volume = |o: &&SceneObject| o.size_m().x * o.size_m().y * o.size_m().z;
        candidates.sort_by(|a, b| volume(a).total_cmp(&volume(b)));
        let pick = if small {
            candidates[0]
        } else {
            candidates[candidates.len() - 1]
        };
        candidates = vec![pick];
    }
    Ok(candidates)
}

/// A command resolved against a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundedCommand {
    pub parsed: ParsedCommand,
    pub movable_id: u16,
    pub reference_ids: Vec<u16>,
    /// The chosen reading's score less the best rival meaning's (0..1; see [`Reading::score`]).
    pub confidence: f32,
    /// Every reading considered, with what grounding made of it (for the Parse document).
    pub readings: Vec<String>,
}

/// An object's part in a command: defined by the grounded command (its movable object, its
/// references, everything else irrelevant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Movable,
    Reference,
    Irrelevant,
}

impl Role {
    pub fn of(id: u16, grounded: &GroundedCommand) -> Role {
        if id == grounded.movable_id {
            Role::Movable
        } else if grounded.reference_ids.contains(&id) {
            Role::Reference
        } else {
            Role::Irrelevant
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Movable => "movable",
            Role::Reference => "reference",
            Role::Irrelevant => "irrelevant",
        }
    }
}

impl GroundedCommand {
    /// A grounding known without parsing (an instance's truth): the data generator, which
    /// made the sentence from these objects, and the judge's own region in triage.
    pub fn known(movable_id: u16, reference_ids: &[u16], relation: Relation) -> GroundedCommand {
        GroundedCommand {
            parsed: ParsedCommand {
                movable: String::new(),
                references: vec![],
                relation,
            },
            movable_id,
            reference_ids: reference_ids.to_vec(),
            confidence: 1.0,
            readings: vec!["known (not parsed): the instance's truth".to_string()],
        }
    }
}

/// The grounded command in the one canonical wording the model was trained on ("Put the red
/// mug to the left of the white bowl"): what the diffusion model reads by default
/// ([`crate::sampler::diffusion::TextInput::Parsed`]), so wording the parser understands but
/// training never used ("atop", "should end up") conditions the model like its training text.
/// Objects are named by colour and label; which object is which reaches the model through the
/// type embeddings, not the words.
pub fn canonical_command(scene: &Scene, grounded: &GroundedCommand) -> String {
    let name = |id: u16| {
        scene
            .object(id)
            .map(|o| format!("the {} {}", o.color_name, o.label))
            .unwrap_or_else(|| "the object".to_string())
    };
    let references: Vec<String> = grounded.reference_ids.iter().map(|&id| name(id)).collect();
    format!(
        "Put {} {} {}",
        name(grounded.movable_id),
        grounded.parsed.relation.phrase(),
        references.join(" and ")
    )
}

fn ground_reading(scene: &Scene, r: &Reading) -> Result<(u16, Vec<u16>), LanguageError> {
    let movable = ground_phrase(scene, &r.movable)?;
    if movable.fixed {
        return Err(LanguageError::FixedMovable {
            phrase: r.movable.clone(),
            object: movable.display_name(),
        });
    }
    let mut reference_ids = Vec::new();
    for phrase in &r.references {
        let o = ground_phrase(scene, phrase)?;
        if o.id == movable.id || reference_ids.contains(&o.id) {
            return Err(LanguageError::SelfReference(phrase.clone()));
        }
        reference_ids.push(o.id);
    }
    Ok((movable.id, reference_ids))
}

/// Parses and grounds a command. Of the readings ([`readings`]) those whose phrases name scene
/// objects compete: the best is taken when its score is at least [`CONFIDENT_SCORE`] and no
/// reading of another meaning (other objects or relation) comes within [`COMPETITOR_GAP`];
/// otherwise the command is [`LanguageError::Uncertain`] and lists them. When no reading
/// grounds, the best reading's grounding error is returned.
pub fn ground(scene: &Scene, command: &str) -> Result<GroundedCommand, LanguageError> {
    let all = readings(command)?;
    let grounded: Vec<(&Reading, Result<(u16, Vec<u16>), LanguageError>)> =
        all.iter().map(|r| (r, ground_reading(scene, r))).collect();
    let described = || {
        describe_readings(grounded.iter().map(|(r, g)| {
            let what = match g {
                Ok((m, refs)) => {
                    let name = |id: &u16| {
                        scene
                            .object(*id)
                            .map(|o| o.display_name())
                            .unwrap_or_default()
                    };
                    format!(
                        "grounds to {} and {}",
                        name(m),
                        refs.iter().map(name).collect::<Vec<_>>().join(", ")
                    )
                }
                Err(e) => format!(
                    "does not ground ({})",
                    e.to_string().lines().next().unwrap_or("")
                ),
            };
            (*r, Some(what))
        }))
    };
    let viable: Vec<(&Reading, (u16, Vec<u16>))> = grounded
        .iter()
        .filter_map(|(r, g)| g.as_ref().ok().map(|g| (*r, g.clone())))
        .collect();
    let Some((best, (movable_id, reference_ids))) = viable.first().cloned() else {
        // Nothing grounds: the best reading's own error says what to fix.
        return Err(grounded
            .into_iter()
            .find_map(|(_, g)| g.err())
            .unwrap_or_else(|| LanguageError::NoRelation(command.to_string())));
    };
    let rival = viable
        .iter()
        .skip(1)
        .find(|(r, g)| (r.relation, g) != (best.relation, &(movable_id, reference_ids.clone())))
        .map(|(r, _)| r.score)
        .unwrap_or(0.0);
    if best.score < CONFIDENT_SCORE || best.score - rival < COMPETITOR_GAP {
        return Err(LanguageError::Uncertain {
            command: command.to_string(),
            readings: described(),
        });
    }
    Ok(GroundedCommand {
        parsed: ParsedCommand {
            movable: best.movable.clone(),
            references: best.references.clone(),
            relation: best.relation,
        },
        movable_id,
        reference_ids,
        confidence: best.score - rival,
        readings: described()
            .lines()
            .map(|l| l.trim_start_matches("  - ").to_string())
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> ParsedCommand {
        parse(s).unwrap()
    }

    #[test]
    fn parses_the_six_relations_with_common_phrasings() {
        assert_eq!(
            p("put the can to the left of the bowl").relation,
            Relation::LeftOf
        );
        assert_eq!(
            p("Place the red mug on the left side of the plate.").relation,
            Relation::LeftOf
        );
        assert_eq!(
            p("move the box right of the can").relation,
            Relation::RightOf
        );
        assert_eq!(
            p("set the bottle in front of the bowl").relation,
            Relation::InFrontOf
        );
        assert_eq!(
            p("could you put the block behind the mug please").relation,
            Relation::Behind
        );
        assert_eq!(
            p("put the spicy chips on the plate").relation,
            Relation::OnTopOf
        );
        assert_eq!(
            p("stack the block onto the box").relation,
            Relation::OnTopOf
        );
        let b = p("place the can between the bowl and the red box");
        assert_eq!(b.relation, Relation::Between);
        assert_eq!(
            b.references,
            vec!["the bowl".to_string(), "the red box".to_string()]
        );
    }

    #[test]
    fn strips_verbs_and_politeness_from_the_movable() {
        let c = p("Could you please put the small red mug on top of the plate?");
        assert_eq!(c.movable, "the small red mug");
        assert_eq!(c.references, vec!["the plate".to_string()]);
        assert_eq!(c.relation, Relation::OnTopOf);
    }

    #[test]
    fn longest_phrase_wins_at_a_position() {
        // "on the left side of" must not parse as "on" (on top of).
        let c = p("put the can on the left side of the box");
        assert_eq!(c.relation, Relation::LeftOf);
        assert_eq!(c.references, vec!["the box".to_string()]);
    }

    #[test]
    fn anchored_phrases_stay_in_the_object_phrase() {
        let c = p("put the mug near the plate to the left of the bowl");
        assert_eq!(c.movable, "the mug near the plate");
        assert_eq!(c.references, vec!["the bowl".to_string()]);
        assert_eq!(c.relation, Relation::LeftOf);
    }

    #[test]
    fn malformed_commands_are_clear_errors() {
        assert_eq!(parse("   "), Err(LanguageError::Empty));
        assert!(matches!(
            parse("dance with the bowl"),
            Err(LanguageError::NoRelation(_))
        ));
        assert!(matches!(
            parse("put it left of the bowl"),
            Err(LanguageError::NoMovable(..))
        ));
        assert!(matches!(
            parse("put the can left of"),
            Err(LanguageError::NoReference(..))
        ));
        assert!(matches!(
            parse("put the can between the bowl"),
            Err(LanguageError::BetweenNeedsTwo(_))
        ));
    }
}
