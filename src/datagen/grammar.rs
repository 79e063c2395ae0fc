//! The instruction grammar: many verbs, relation phrasings, templates and ways to name an
//! object (label, category, synonym, colour, size, a nearby object), so a model cannot learn a
//! handful of templates. A set of phrasings never appears in training: whole templates, some
//! verbs, some relation phrasings and some synonyms are held out for testing generalisation to
//! new wording.
//!
//! The generator never asks the parser what its sentences mean: it is the source of their
//! truth. It knows which objects each word it uses could name ([`Description::referents`]:
//! a noun fits every object any of whose names shares its head word, a colour every object of
//! that colour, a size word or a nearby object only with a clear margin) and emits an
//! expression only when exactly the intended object fits it. Evaluation then scores the
//! parser's reading of the sentence against that truth.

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

/// How much smaller (or larger) by volume the object a size word picks must be than every other
/// object its noun fits: "the small mug" needs a mug clearly smaller than the other mugs.
pub const SIZE_RATIO: f32 = 1.5;
/// "The mug near the plate": the next candidate must be this much farther from the anchor (and
/// [`ANCHOR_RATIO`] times as far), and the named one within [`ANCHOR_REACH_M`] of it.
pub const ANCHOR_MARGIN_M: f32 = 0.05;
pub const ANCHOR_RATIO: f32 = 1.5;
pub const ANCHOR_REACH_M: f32 = 0.35;

/// A size word of a description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SizeWord {
    Small,
    Large,
}

/// How the generator names one object, in its parts; [`Description::referents`] says which
/// objects of a scene fit it, [`Description::text`] how it reads.
#[derive(Debug, Clone, PartialEq)]
pub struct Description {
    pub noun: String,
    pub colour: Option<String>,
    pub size: Option<(SizeWord, &'static str)>,
    /// "near" / "beside" / ... and the anchor object's own (proven) description.
    pub anchor: Option<(&'static str, u16, Box<Description>)>,
}

/// Lower-case stem of a word: plural "s" dropped, so "chips" and "chip" are one word.
fn stem(w: &str) -> String {
    let w = w.to_lowercase();
    match w.strip_suffix('s') {
        Some(s) if s.len() >= 3 && !s.ends_with('s') => s.to_string(),
        _ => w,
    }
}

/// Every name an object answers to: label, category, synonyms (held-out ones too: a reader may
/// use any of them).
fn names_of(o: &SceneObject) -> impl Iterator<Item = &str> {
    std::iter::once(o.label.as_str())
        .chain(std::iter::once(o.category.as_str()))
        .chain(o.synonyms.iter().map(String::as_str))
}

/// Whether `noun` could be read as naming `o`: it is one of its names, or its head word (its
/// last) is any word of any of its names. Generous on purpose: a noun that might mean an object
/// counts as meaning it, so "the bowl" fits the "dish bowl" and the "bowl".
pub fn noun_fits(noun: &str, o: &SceneObject) -> bool {
    let noun = noun.to_lowercase();
    let Some(head) = noun.split_whitespace().last().map(stem) else {
        return false;
    };
    names_of(o).any(|n| n.to_lowercase() == noun || n.split_whitespace().any(|w| stem(w) == head))
}

/// Whether colour word `c` could describe `o`: its colour, or a word of its names ("red bull").
pub fn colour_fits(c: &str, o: &SceneObject) -> bool {
    o.color_name.eq_ignore_ascii_case(c)
        || names_of(o).any(|n| n.split_whitespace().any(|w| w.eq_ignore_ascii_case(c)))
}

fn volume_m3(o: &SceneObject) -> f32 {
    let s = o.size_m();
    s.x * s.y * s.z
}

impl Description {
    pub fn plain(noun: &str, colour: Option<&str>) -> Description {
        Description {
            noun: noun.to_string(),
            colour: colour.map(str::to_string),
            size: None,
            anchor: None,
        }
    }

    /// The objects of `scene` this description could be read as naming (scene order). It names
    /// an object unambiguously only when this is exactly that one object.
    pub fn referents<'s>(&self, scene: &'s Scene) -> Vec<&'s SceneObject> {
        let mut fits: Vec<&SceneObject> = scene
            .objects
            .iter()
            .filter(|o| noun_fits(&self.noun, o))
            .filter(|o| self.colour.as_deref().is_none_or(|c| colour_fits(c, o)))
            .collect();
        if let Some((word, _)) = self.size {
            // A size word compares the objects the rest of the phrase fits; it picks one only
            // when that one is clearly the smallest (largest).
            if fits.len() < 2 {
                return fits;
            }
            let mut by_volume = fits.clone();
            by_volume.sort_by(|a, b| volume_m3(a).total_cmp(&volume_m3(b)));
            let (pick, rest_extreme) = match word {
                SizeWord::Small => (by_volume[0], volume_m3(by_volume[1])),
                SizeWord::Large => (
                    by_volume[by_volume.len() - 1],
                    volume_m3(by_volume[by_volume.len() - 2]),
                ),
            };
            let v = volume_m3(pick);
            let clear = match word {
                SizeWord::Small => rest_extreme >= v * SIZE_RATIO,
                SizeWord::Large => v >= rest_extreme * SIZE_RATIO,
            };
            return if clear { vec![pick] } else { fits };
        }
        if let Some((_, anchor_id, anchor)) = &self.anchor {
            let anchor_refs = anchor.referents(scene);
            let [a] = anchor_refs.as_slice() else {
                // The anchor itself is ambiguous: so is the whole.
                return fits;
            };
            if a.id != *anchor_id {
                return fits;
            }
            fits.retain(|o| o.id != a.id);
            let at = a.world_from_object.translation.truncate();
            let mut near: Vec<(&SceneObject, f32)> = fits
                .iter()
                .map(|o| {
                    (
                        *o,
                        (o.world_from_object.translation.truncate() - at).length(),
                    )
                })
                .collect();
            near.sort_by(|x, y| x.1.total_cmp(&y.1));
            return match near.as_slice() {
                [(one, d)] if *d <= ANCHOR_REACH_M => vec![*one],
                [(one, d1), (_, d2), ..]
                    if *d1 <= ANCHOR_REACH_M
                        && *d2 >= d1 + ANCHOR_MARGIN_M
                        && *d2 >= d1 * ANCHOR_RATIO =>
                {
                    vec![*one]
                }
                _ => fits,
            };
        }
        fits
    }

    /// Whether it names exactly `target` in `scene`.
    pub fn names(&self, scene: &Scene, target: u16) -> bool {
        matches!(self.referents(scene).as_slice(), [one] if one.id == target)
    }

    /// "the small red mug near the white plate".
    pub fn text(&self) -> String {
        let mut s = "the".to_string();
        if let Some((_, w)) = self.size {
            s.push(' ');
            s.push_str(w);
        }
        if let Some(c) = &self.colour {
            s.push(' ');
            s.push_str(c);
        }
        s.push(' ');
        s.push_str(&self.noun);
        if let Some((word, _, anchor)) = &self.anchor {
            s.push(' ');
            s.push_str(word);
            s.push(' ');
            s.push_str(&anchor.text());
        }
        s
    }
}

/// The nouns the phrasing may use for `target`: its label always, its category and synonyms
/// unless reserved for the other phrasing.
fn usable_nouns(target: &SceneObject, phrasing: Phrasing) -> Vec<&str> {
    let mut nouns: Vec<&str> = Vec::new();
    for n in names_of(target) {
        let allowed =
            n == target.label || (phrasing == Phrasing::HeldOut) == HELD_OUT_SYNONYMS.contains(&n);
        if allowed && !nouns.contains(&n) {
            nouns.push(n);
        }
    }
    nouns
}

/// Descriptions that name `target` and nothing else in `scene`, each proven by
/// [`Description::names`]: a noun, a colour, a size word, a nearby object.
pub fn object_descriptions(
    scene: &Scene,
    target: &SceneObject,
    phrasing: Phrasing,
    rng: &mut impl Rng,
) -> Vec<Description> {
    let nouns = usable_nouns(target, phrasing);
    let mut plain = Vec::new();
    let mut all = Vec::new();
    for noun in &nouns {
        for colour in [None, Some(target.color_name.as_str())] {
            let d = Description::plain(noun, colour);
            if d.names(scene, target.id) {
                all.push(d.clone());
            }
            plain.push(d);
        }
    }
    let small = *["small", "smaller", "little"]
        .choose(rng)
        .unwrap_or(&"small");
    let large = *["large", "big", "bigger"].choose(rng).unwrap_or(&"large");
    for base in &plain {
        for size in [(SizeWord::Small, small), (SizeWord::Large, large)] {
            let d = Description {
                size: Some(size),
                ..base.clone()
            };
            if base.referents(scene).len() >= 2 && d.names(scene, target.id) {
                all.push(d);
            }
        }
    }
    // Clutter: "the mug near the red plate" (only where that picks the target out).
    let anchor_words: &[&'static str] = if phrasing == Phrasing::Train {
        &["near", "beside"]
    } else {
        &["next to", "closest to"]
    };
    for anchor in scene.objects.iter().filter(|o| o.id != target.id) {
        let anchor_names: Vec<Description> = usable_nouns(anchor, phrasing)
            .iter()
            .flat_map(|n| {
                [
                    Description::plain(n, None),
                    Description::plain(n, Some(anchor.color_name.as_str())),
                ]
            })
            .filter(|d| d.names(scene, anchor.id))
            .collect();
        let (Some(head), Some(anchor_name), Some(word)) = (
            plain.choose(rng),
            anchor_names.choose(rng),
            anchor_words.choose(rng),
        ) else {
            continue;
        };
        let d = Description {
            anchor: Some((word, anchor.id, Box::new(anchor_name.clone()))),
            ..head.clone()
        };
        if d.names(scene, target.id) {
            all.push(d);
        }
    }
    all
}

/// An instruction for moving `movable_id` into `relation` with `reference_ids`, or `None` when
/// the objects cannot be named unambiguously with these phrasings. Its meaning is the
/// arguments: nothing here reads the sentence back.
pub fn generate(
    scene: &Scene,
    movable_id: u16,
    reference_ids: &[u16],
    relation: Relation,
    phrasing: Phrasing,
    rng: &mut impl Rng,
) -> Option<Generated> {
    let obj = |id: u16| scene.object(id);
    let movable_names = object_descriptions(scene, obj(movable_id)?, phrasing, rng);
    let ref_names: Vec<Vec<Description>> = reference_ids
        .iter()
        .map(|&id| Some(object_descriptions(scene, obj(id)?, phrasing, rng)))
        .collect::<Option<_>>()?;
    if movable_names.is_empty() || ref_names.iter().any(Vec::is_empty) {
        return None;
    }
    let (templates, verbs) = if phrasing == Phrasing::Train {
        (TRAIN_TEMPLATES, TRAIN_VERBS)
    } else {
        (HELD_OUT_TEMPLATES, HELD_OUT_VERBS)
    };
    let t = rng.random_range(0..templates.len());
    let rel = relation_phrases(relation, phrasing).choose(rng)?;
    let r = match ref_names.as_slice() {
        [a, b] => format!(
            "{rel} {} and {}",
            a.choose(rng)?.text(),
            b.choose(rng)?.text()
        ),
        [a] => format!("{rel} {}", a.choose(rng)?.text()),
        _ => return None,
    };
    let text = templates[t]
        .replace("{v}", verbs.choose(rng)?)
        .replace("{m}", &movable_names.choose(rng)?.text())
        .replace("{r}", &r)
        .replace("{p}", POLITE.choose(rng)?);
    let template_id = if phrasing == Phrasing::Train {
        t as u16
    } else {
        100 + t as u16
    };
    Some(Generated {
        text: capitalise(&text),
        template_id,
    })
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

    use crate::assets::Shape;
    use crate::geometry::{yaw_pose, Vec3};
    use crate::scene::{Camera, Intrinsics, Table};
    use rand::SeedableRng;

    fn obj(
        id: u16,
        label: &str,
        synonyms: &[&str],
        colour: &str,
        size: f32,
        x: f32,
    ) -> SceneObject {
        let shape = Shape::Box {
            size_m: [size, size, size],
        };
        SceneObject {
            id,
            asset_id: format!("test/{label}"),
            label: label.into(),
            category: label.rsplit(' ').next().unwrap_or(label).into(),
            synonyms: synonyms.iter().map(|s| s.to_string()).collect(),
            color_name: colour.into(),
            color_rgb: [128, 128, 128],
            mesh: shape.to_mesh().unwrap(),
            shape,
            world_from_object: yaw_pose(Vec3::new(x, 0.0, 0.0), 0.0),
            fixed: false,
        }
    }

    fn scene(objects: Vec<SceneObject>) -> Scene {
        Scene {
            name: "grammar".into(),
            seed: None,
            table: Table {
                size_m: [1.2, 0.8],
                color_rgb: [170, 140, 100],
            },
            camera: Camera::looking_at(
                Intrinsics::from_fov(64, 48, 1.0),
                Vec3::new(0.0, -0.6, 0.5),
                Vec3::ZERO,
            ),
            objects,
            instructions: vec![],
            images: None,
        }
    }

    /// Every description the generator emits for every object, over many draws.
    fn emitted(scene: &Scene, target: u16) -> Vec<String> {
        let mut out = Vec::new();
        for seed in 0..40 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            for phrasing in [Phrasing::Train, Phrasing::HeldOut] {
                let t = scene.object(target).unwrap();
                out.extend(
                    object_descriptions(scene, t, phrasing, &mut rng)
                        .iter()
                        .map(Description::text),
                );
            }
        }
        out.sort();
        out.dedup();
        out
    }

    #[test]
    fn two_alike_objects_are_never_named_by_noun_or_colour_alone() {
        // Two red mugs of nearly one size (volume ratio 1.2 < SIZE_RATIO), side by side.
        let s = scene(vec![
            obj(1, "mug", &["cup"], "red", 0.08, -0.05),
            obj(2, "mug", &["cup"], "red", 0.085, 0.05),
            obj(3, "plate", &[], "white", 0.1, 0.4),
        ]);
        for target in [1, 2] {
            let names = emitted(&s, target);
            for bad in [
                "the mug",
                "the red mug",
                "the cup",
                "the red cup",
                "the small mug",
                "the large mug",
            ] {
                assert!(
                    !names.iter().any(|n| n == bad),
                    "{bad} emitted for {target}: {names:?}"
                );
            }
            // Neither is clearly nearer the plate (0.35 vs 0.45 m: within the margin rule only
            // for one of them, and beyond reach for the other).
            for n in &names {
                assert!(
                    n.contains(" near ")
                        || n.contains(" beside ")
                        || n.contains(" next to ")
                        || n.contains(" closest to "),
                    "{n}"
                );
            }
        }
        // The plate is unique: its plain names are emitted.
        assert!(emitted(&s, 3).contains(&"the plate".to_string()));
    }

    #[test]
    fn a_size_word_needs_a_clear_size_difference() {
        let s = scene(vec![
            obj(1, "mug", &[], "red", 0.05, -0.3),
            obj(2, "mug", &[], "red", 0.1, 0.3),
        ]);
        let small = emitted(&s, 1);
        assert!(
            small
                .iter()
                .any(|n| n.contains("small") || n.contains("little")),
            "{small:?}"
        );
        assert!(small
            .iter()
            .all(|n| !n.contains("large") && !n.contains("big")));
        let large = emitted(&s, 2);
        assert!(
            large
                .iter()
                .any(|n| n.contains("large") || n.contains("big")),
            "{large:?}"
        );
        assert!(!large.contains(&"the mug".to_string()));
    }

    #[test]
    fn a_noun_that_could_mean_two_objects_is_not_used() {
        // "bowl" fits both the bowl and the "dish bowl"; "dish" fits the dish bowl and the
        // ramekin whose synonym is "dish".
        let s = scene(vec![
            obj(1, "bowl", &[], "blue", 0.1, -0.3),
            obj(2, "dish bowl", &[], "blue", 0.1, 0.0),
            obj(3, "ramekin", &["dish"], "white", 0.06, 0.3),
        ]);
        for target in [1, 2] {
            let names = emitted(&s, target);
            assert!(
                !names
                    .iter()
                    .any(|n| n == "the bowl" || n == "the blue bowl"),
                "{names:?}"
            );
        }
        assert!(!emitted(&s, 3).iter().any(|n| n.starts_with("the dish")));
        assert!(
            !emitted(&s, 2).iter().any(|n| n.starts_with("the dish bowl")
                && !n.contains(" near ")
                && !n.contains(" beside ")
                && !n.contains(" next to ")
                && !n.contains(" closest to "))
        );
        assert!(emitted(&s, 3).contains(&"the ramekin".to_string()));
    }

    #[test]
    fn every_emitted_description_names_its_object_alone() {
        // A brute-force check of the emitted instructions' object phrases on a cluttered scene:
        // for each object, each emitted text is produced by a description naming it alone, and
        // no other object's emitted texts share it.
        let s = scene(vec![
            obj(1, "mug", &["cup"], "red", 0.05, -0.45),
            obj(2, "mug", &["cup"], "red", 0.1, -0.15),
            obj(3, "mug", &["cup"], "blue", 0.08, 0.1),
            obj(4, "plate", &[], "white", 0.12, 0.35),
            obj(5, "cup", &[], "green", 0.07, 0.5),
        ]);
        let per: Vec<Vec<String>> = (1..=5).map(|id| emitted(&s, id)).collect();
        for (i, a) in per.iter().enumerate() {
            for (j, b) in per.iter().enumerate() {
                if i != j {
                    assert!(a.iter().all(|n| !b.contains(n)), "{a:?} vs {b:?}");
                }
            }
        }
        // "cup" fits every mug (a synonym) and the cup: never used alone.
        assert!(per.iter().flatten().all(|n| n != "the cup"));
        assert!(per[4].contains(&"the green cup".to_string()));
    }

    #[test]
    fn the_grammar_never_reads_its_sentences_back() {
        // The generator is the truth evaluation scores the parser against: it must not ask the
        // parser (or grounding) what it meant.
        let src = include_str!("grammar.rs");
        let code = &src[..src.find("#[cfg(test)]").unwrap_or(src.len())];
        for forbidden in [concat!("lang", "uage::"), concat!("gro", "und(")] {
            assert!(!code.contains(forbidden), "grammar.rs calls {forbidden}");
        }
    }
}
