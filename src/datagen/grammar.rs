//! The instruction grammar: many verbs, relation phrasings, templates and ways to name an
//! object (label, category, synonym, colour, size), so a model cannot learn a handful of
//! templates. A set of phrasings never appears in training: whole templates, some verbs, some
//! relation phrasings and some synonyms are held out for testing generalisation to new wording.
//!
//! Every generated instruction is checked with the parser's own grounding
//! ([`crate::language::ground`]): it must resolve to the intended objects and relation.

use crate::language;
use crate::relation::Relation;
use crate::scene::{Scene, SceneObject};
use rand::seq::IndexedRandom;
use rand::Rng;

/// Which phrasings to draw from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phrasing {
    /// The training phrasings.
    Train,
    /// Only phrasings never used in training (new templates, verbs, relation words, synonyms).
    HeldOut,
}

const TRAIN_VERBS: &[&str] = &[
    "put", "place", "move", "set", "position", "bring", "drop", "lay", "stand",
];
const HELD_OUT_VERBS: &[&str] = &["relocate", "shift", "transfer"];

/// Templates: `{v}` verb, `{m}` movable, `{r}` relation phrase with reference(s), `{p}` politeness.
const TRAIN_TEMPLATES: &[&str] = &[
    "{v} {m} {r}",
    "{p} {v} {m} {r}",
    "{v} {m} {r}, please",
    "{p} {v} {m} {r}?",
    "now {v} {m} {r}",
    "{v} {m} so that it is {r}",
    "{v} {m} {r}, thanks",
    "{p} {v} {m} so that it is {r}",
    "{v} {m} {r}.",
];
const HELD_OUT_TEMPLATES: &[&str] = &[
    "i would like you to {v} {m} {r}",
    "{m} should end up {r}",
    "go ahead and {v} {m} {r}",
];
const POLITE: &[&str] = &["please", "could you", "can you", "would you", "kindly"];

fn relation_phrases(relation: Relation, phrasing: Phrasing) -> &'static [&'static str] {
    use Phrasing::*;
    use Relation::*;
    match (relation, phrasing) {
        (LeftOf, Train) => &[
            "to the left of",
            "left of",
            "on the left side of",
            "on the left of",
            "at the left of",
        ],
        (LeftOf, HeldOut) => &["on the left hand side of", "to the left side of"],
        (RightOf, Train) => &[
            "to the right of",
            "right of",
            "on the right side of",
            "on the right of",
            "at the right of",
        ],
        (RightOf, HeldOut) => &["on the right hand side of", "to the right side of"],
        (InFrontOf, Train) => &["in front of", "to the front of", "before"],
        (InFrontOf, HeldOut) => &["at the front of"],
        (Behind, Train) => &["behind", "in back of"],
        (Behind, HeldOut) => &["at the back of", "to the back of"],
        (OnTopOf, Train) => &["on top of", "onto", "on", "on to"],
        (OnTopOf, HeldOut) => &["atop", "upon"],
        (Between, Train) => &["between"],
        (Between, HeldOut) => &["in between"],
    }
}

/// Synonyms reserved for the held-out phrasings (never used to name an object in training).
// ("coffee mug" is not here: it is a TurboSquid object's own label.)
pub const HELD_OUT_SYNONYMS: &[&str] = &[
    "soda can",
    "saucer",
    "flask",
    "toy block",
    "package",
    "basin",
];

/// A generated instruction.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    pub text: String,
    /// Index of the template in the train list, or 100 + index in the held-out list.
    pub template_id: u16,
}

/// Names that pick out `target` among the scene's objects, checked with the parser's grounding.
fn object_names(
    scene: &Scene,
    target: &SceneObject,
    phrasing: Phrasing,
    rng: &mut impl Rng,
) -> Vec<String> {
    let nouns: Vec<&str> = std::iter::once(target.label.as_str())
        .chain(std::iter::once(target.category.as_str()))
        .chain(target.synonyms.iter().map(String::as_str))
        .filter(|n| {
            (phrasing == Phrasing::HeldOut) == HELD_OUT_SYNONYMS.contains(n) || *n == target.label
        })
        .collect();
    let same_label: Vec<&SceneObject> = scene
        .objects
        .iter()
        .filter(|o| o.label == target.label)
        .collect();
    let volume = |o: &SceneObject| o.size_m().x * o.size_m().y * o.size_m().z;
    let size_word = if same_label.len() > 1 {
        let smallest = same_label.iter().all(|o| volume(o) >= volume(target));
        let largest = same_label.iter().all(|o| volume(o) <= volume(target));
        match (smallest, largest) {
            (true, false) => Some(
                *["small", "smaller", "little"]
                    .choose(rng)
                    .unwrap_or(&"small"),
            ),
            (false, true) => Some(*["large", "big", "bigger"].choose(rng).unwrap_or(&"large")),
            _ => None,
        }
    } else {
        None
    };
    let mut names = Vec::new();
    for noun in nouns {
        names.push(format!("the {noun}"));
        names.push(format!("the {} {noun}", target.color_name));
        if let Some(s) = size_word {
            names.push(format!("the {s} {noun}"));
            names.push(format!("the {s} {} {noun}", target.color_name));
        }
    }
    // Clutter: "the mug near the red plate" (only where that picks the target out).
    let anchor_words: &[&str] = if phrasing == Phrasing::Train {
        &["near", "beside"]
    } else {
        &["next to", "closest to"]
    };
    let plain: Vec<String> = names
        .iter()
        .filter(|n| n.split(' ').count() == 2)
        .cloned()
        .collect();
    for anchor in scene.objects.iter().filter(|o| o.id != target.id) {
        let (Some(head), Some(word)) = (plain.choose(rng), anchor_words.choose(rng)) else {
            break;
        };
        names.push(format!(
            "{head} {word} the {} {}",
            anchor.color_name, anchor.label
        ));
    }
    names.retain(|n| language::ground_phrase(scene, n).is_ok_and(|o| o.id == target.id));
    names
}

/// An instruction for moving `movable_id` into `relation` with `reference_ids`, or `None` when
/// the objects cannot be named unambiguously with these phrasings.
pub fn generate(
    scene: &Scene,
    movable_id: u16,
    reference_ids: &[u16],
    relation: Relation,
    phrasing: Phrasing,
    rng: &mut impl Rng,
) -> Option<Generated> {
    let obj = |id: u16| scene.object(id);
    let movable_names = object_names(scene, obj(movable_id)?, phrasing, rng);
    let ref_names: Vec<Vec<String>> = reference_ids
        .iter()
        .map(|&id| Some(object_names(scene, obj(id)?, phrasing, rng)))
        .collect::<Option<_>>()?;
    if movable_names.is_empty() || ref_names.iter().any(Vec::is_empty) {
        return None;
    }
    let templates = if phrasing == Phrasing::Train {
        TRAIN_TEMPLATES
    } else {
        HELD_OUT_TEMPLATES
    };
    let verbs = if phrasing == Phrasing::Train {
        TRAIN_VERBS
    } else {
        HELD_OUT_VERBS
    };
    for _ in 0..8 {
        let t = rng.random_range(0..templates.len());
        let rel = relation_phrases(relation, phrasing).choose(rng)?;
        let r = match ref_names.as_slice() {
            [a, b] => format!("{rel} {} and {}", a.choose(rng)?, b.choose(rng)?),
            [a] => format!("{rel} {}", a.choose(rng)?),
            _ => return None,
        };
        let text = templates[t]
            .replace("{v}", verbs.choose(rng)?)
            .replace("{m}", movable_names.choose(rng)?)
            .replace("{r}", &r)
            .replace("{p}", POLITE.choose(rng)?);
        let text = capitalise(&text);
        // The one source of truth on what a command means: the parser and grounding.
        if let Ok(g) = language::ground(scene, &text) {
            if g.movable_id == movable_id
                && g.reference_ids == reference_ids
                && g.parsed.relation == relation
            {
                let template_id = if phrasing == Phrasing::Train {
                    t as u16
                } else {
                    100 + t as u16
                };
                return Some(Generated { text, template_id });
            }
        }
    }
    None
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_and_held_out_phrasings_are_disjoint() {
        for r in Relation::ALL {
            for p in relation_phrases(r, Phrasing::HeldOut) {
                assert!(!relation_phrases(r, Phrasing::Train).contains(p));
            }
        }
        assert!(HELD_OUT_VERBS.iter().all(|v| !TRAIN_VERBS.contains(v)));
        assert!(HELD_OUT_TEMPLATES
            .iter()
            .all(|t| !TRAIN_TEMPLATES.contains(t)));
    }
}
