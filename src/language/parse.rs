//! From a free-form English command to its readings: (movable phrase, reference phrase(s),
//! relation), each with a score. People write the six relations in many ways; this module
//! normalises the sentence (case, punctuation, hyphens, contractions, possessives such as "the
//! bowl's left-hand side"), then finds every relation cue (strong: "to the left of", "on the far
//! side of", "between me and", "closer to me than"; weak: "next to", "beside", "near", which do
//! not say which side) and builds one reading per cue, plus an inverted reading for clauses that
//! state the relation from the reference ("so that the bowl is on its right"). Grounding
//! ([`super::ground`]) keeps the readings whose phrases name scene objects and decides whether
//! one is clearly best.

use crate::relation::Relation;

/// A reading of a command: what it would mean, how plausible the wording makes it, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    pub movable: String,
    pub references: Vec<String>,
    pub relation: Relation,
    /// 0..1: how directly the wording states this (a strong cue ~0.95, a side given only after a
    /// weak cue ~0.8, one side of a weak cue that names none 0.4).
    pub score: f32,
    /// The cue and rule behind it ("'on the far side of' (behind)").
    pub why: String,
}

/// Scores at or above this, with no close competitor, are confident.
pub const CONFIDENT_SCORE: f32 = 0.6;
/// A competing reading of another meaning within this of the best makes the parse uncertain.
pub const COMPETITOR_GAP: f32 = 0.25;

#[derive(Clone, Copy, PartialEq, Debug)]
enum Cue {
    Strong(Relation),
    /// "next to", "beside": left or right, the command does not say which.
    Weak,
}

/// Strong relation phrases (after normalisation). Matched longest first at each position.
fn strong_phrases() -> Vec<(Vec<&'static str>, Relation)> {
    use Relation::*;
    let mut out: Vec<(Vec<&'static str>, Relation)> = Vec::new();
    let mut add = |p: &'static str, r: Relation| out.push((p.split(' ').collect(), r));
    for (side, rel) in [("left", LeftOf), ("right", RightOf)] {
        for template in [
            "to the {} of",
            "{} of",
            "on the {} side of",
            "on the {} of",
            "at the {} of",
            "on the {} hand side of",
            "to the {} hand side of",
            "to the {} side of",
            "{}wards of",
            "on the far {} of",
            "at the {} side of",
            "by the {} side of",
            "{} side of",
            "{} to",
        ] {
            add(leak(template.replace("{}", side)), rel);
        }
    }
    // Every light preposition, with or without "the", around a direction word and an optional
    // "side" (edges, ends and flanks become "side" in `normalise_words`): "by the front side
    // of", "along the left of", "in the back of", "front of".
    for (dir, rel) in [
        ("left", LeftOf),
        ("right", RightOf),
        ("front", InFrontOf),
        ("near", InFrontOf),
        ("back", Behind),
        ("far", Behind),
    ] {
        for prep in LIGHT_PREPOSITIONS {
            for det in ["", "the"] {
                for side in ["", "side"] {
                    // "near"/"far" without "side" are other words ("near" is a weak cue); a
                    // bare "back of" is too often the back of an object being named.
                    let needs_side = matches!(dir, "near" | "far");
                    if (needs_side && side.is_empty())
                        || (prep.is_empty() && !det.is_empty())
                        || (dir == "back" && prep.is_empty() && side.is_empty())
                    {
                        continue;
                    }
                    let words: Vec<&str> = [*prep, det, dir, side, "of"]
                        .into_iter()
                        .filter(|w| !w.is_empty())
                        .collect();
                    add(leak(words.join(" ")), rel);
                }
            }
        }
    }
    for p in [
        "in front of",
        "to the front of",
        "at the front of",
        "before",
        "on the near side of",
        "on the front side of",
        "at the near side of",
        "to the near side of",
        "on the front of",
    ] {
        add(p, InFrontOf);
    }
    for viewer in VIEWERS {
        for p in [
            format!("between {viewer} and"),
            format!("closer to {viewer} than"),
            format!("nearer to {viewer} than"),
            format!("nearer {viewer} than"),
        ] {
            add(leak(p), InFrontOf);
        }
        for far in ["farther", "further"] {
            for p in [
                format!("{far} from {viewer} than"),
                format!("{far} away from {viewer} than"),
            ] {
                add(leak(p), Behind);
            }
        }
        add(leak(format!("away from {viewer} behind")), Behind);
    }
    for p in [
        "behind",
        "in back of",
        "at the back of",
        "to the back of",
        "on the far side of",
        "at the far side of",
        "to the far side of",
        "on the back side of",
        "on the back of",
    ] {
        add(p, Behind);
    }
    for p in [
        "on top of",
        "on the top of",
        "on the top side of",
        "onto the top of",
        "at the top of",
        "on to",
        "onto",
        "atop",
        "upon",
        "on",
        "into",
        "in",
        "inside",
        "on top",
    ] {
        add(p, OnTopOf);
    }
    for p in [
        "between",
        "in between",
        "inbetween",
        "in the gap between",
        "midway between",
        "halfway between",
        "in the middle between",
        "to the midpoint between",
        "at the midpoint between",
        "in the space between",
        "right between",
        "exactly between",
        "in the middle of",
    ] {
        add(p, Between);
    }
    out.sort_by(|a, b| b.0.len().cmp(&a.0.len()));
    out.dedup_by(|a, b| a.0 == b.0);
    out
}

/// Prepositions that may stand before a direction phrase ("" = none: "left of the bowl").
const LIGHT_PREPOSITIONS: &[&str] = &[
    "", "on", "at", "to", "by", "along", "toward", "towards", "in", "onto",
];

/// Words that name a direction or a relation: the parts run-together spellings are split into
/// ("infront", "ontop", "lefthand", "backside").
const RELATION_PARTS: &[&str] = &[
    "in", "on", "front", "top", "left", "right", "hand", "side", "back", "between", "near", "far",
    "rear", "up", "upper", "edge", "behind", "of",
];

/// Whole words of the lexicon that must not be split ("onto", "upon", "inside").
const WHOLE_WORDS: &[&str] = &[
    "onto",
    "into",
    "upon",
    "inside",
    "beside",
    "besides",
    "behind",
    "before",
    "between",
    "nearby",
    "atop",
    "underneath",
    "upside",
    "offside",
];

/// Direction words a "-ward"/"-wards" derivation may be built on ("leftward" = "left").
const WARD_STEMS: &[&str] = &["left", "right", "rear", "back", "front"];

/// Nouns that, after a direction word, mean the same as "side" ("the left edge of").
const SIDE_NOUNS: &[&str] = &[
    "edge", "edges", "end", "flank", "half", "part", "portion", "area", "sides",
];

/// The ways people build and spell relation words, reduced to the lexicon's: run-together
/// words split ("infront" -> "in front"), "-ward(s)" derivations stemmed ("rearwards" ->
/// "rear"), synonyms of a head ("rear" = "back", "beyond" = behind from the viewer, "betwixt" =
/// "between", "upper side" = "top"), side nouns after a direction ("left edge" = "left side"),
/// and the side of an object named by the viewer ("the side of the bowl facing me" = "the
/// front of the bowl").
fn normalise_words(w: Vec<String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(w.len() + 4);
    for t in w {
        let split = (!WHOLE_WORDS.contains(&t.as_str()) && !RELATION_PARTS.contains(&t.as_str()))
            .then(|| {
                (1..t.len())
                    .filter(|&k| t.is_char_boundary(k))
                    .find_map(|k| {
                        let (a, b) = t.split_at(k);
                        (RELATION_PARTS.contains(&a) && RELATION_PARTS.contains(&b))
                            .then(|| [a.to_string(), b.to_string()])
                    })
            })
            .flatten();
        match split {
            Some(parts) => out.extend(parts),
            None => out.push(t),
        }
    }
    let mut w: Vec<String> = Vec::with_capacity(out.len());
    for t in out {
        let stem = t
            .strip_suffix("wards")
            .or_else(|| t.strip_suffix("ward"))
            .filter(|s| WARD_STEMS.contains(s));
        // "rearward(s) of" / "backward(s) of" say behind; "leftwards of" = "left of".
        let t = match stem {
            Some("rear" | "back") => "behind".to_string(),
            Some(s) => s.to_string(),
            None => t,
        };
        let prev = w.last().map(String::as_str);
        // "left hand" = "left" (also when it was written "lefthand").
        if t == "hand" && matches!(prev, Some("left" | "right")) {
            continue;
        }
        let t = match t.as_str() {
            "rear" => "back".to_string(),
            "beyond" => "behind".to_string(),
            "betwixt" => "between".to_string(),
            n if SIDE_NOUNS.contains(&n)
                && matches!(
                    prev,
                    Some("left" | "right" | "front" | "back" | "near" | "far")
                ) =>
            {
                "side".to_string()
            }
            _ => t,
        };
        // "upper side/surface" and "top side/surface" are the top.
        if matches!(t.as_str(), "side" | "surface" | "face")
            && matches!(prev, Some("upper" | "top"))
        {
            w.pop();
            w.push("top".to_string());
            continue;
        }
        w.push(t);
    }
    viewer_sides(w)
}

/// How the viewer is named ("closer to me than", "the side of the bowl facing the camera").
const VIEWERS: &[&str] = &["me", "the camera", "you", "the viewer", "us", "the robot"];

/// The number of words of a viewer phrase at the start of `w`, if one is there.
fn is_viewer(w: &[String]) -> Option<usize> {
    VIEWERS.iter().find_map(|v| {
        let v: Vec<&str> = v.split(' ').collect();
        (w.len() >= v.len() && w.iter().zip(&v).all(|(a, b)| a == b)).then_some(v.len())
    })
}

/// "[on] the side of X facing me" -> "in front of X"; "... away from me" -> "behind X";
/// "towards me from X" -> "in front of X".
fn viewer_sides(mut w: Vec<String>) -> Vec<String> {
    let strs = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut i = 0;
    while i + 2 < w.len() {
        if matches!(w[i].as_str(), "toward" | "towards") {
            if let Some(n) = is_viewer(&w[i + 1..]) {
                if w.get(i + 1 + n).is_some_and(|x| x == "from") {
                    w.splice(i..i + n + 2, strs(&["in", "front", "of"]));
                }
            }
        }
        if w[i] == "side" && w[i + 1] == "of" {
            // The clause's end: the viewer phrase must be in it.
            let end = (i + 2..w.len())
                .find(|&j| is_punct(&w[j]))
                .unwrap_or(w.len());
            let found = (i + 2..end).find_map(|j| {
                let (rel, len) = match w[j].as_str() {
                    "facing" | "faces" | "face" | "toward" | "towards" | "nearest" | "closest" => {
                        (["in", "front", "of"].as_slice(), 1)
                    }
                    "away" if w.get(j + 1).is_some_and(|x| x == "from") => {
                        (["behind"].as_slice(), 2)
                    }
                    "farthest" | "furthest" => (["behind"].as_slice(), 1),
                    _ => return None,
                };
                let skip = w.get(j + len).is_some_and(|x| x == "to" || x == "from") as usize;
                is_viewer(&w[j + len + skip..]).map(|n| (j, j + len + skip + n, rel))
            });
            if let Some((from, to, rel)) = found {
                // Drop "[on|at|to] the" before "side of" and the viewer phrase.
                let mut start = i;
                if start >= 1 && w[start - 1] == "the" {
                    start -= 1;
                }
                if start >= 1 && matches!(w[start - 1].as_str(), "on" | "at" | "to" | "by") {
                    start -= 1;
                }
                // "the side of the bowl that faces me": the relative pronoun goes too.
                let mut reference: Vec<String> = w[i + 2..from].to_vec();
                while reference
                    .last()
                    .is_some_and(|x| matches!(x.as_str(), "that" | "which" | "is"))
                {
                    reference.pop();
                }
                let mut out: Vec<String> = w[..start].to_vec();
                out.extend(strs(rel));
                out.extend(reference);
                out.extend(w[to..].iter().cloned());
                w = out;
            }
        }
        i += 1;
    }
    w
}

/// Words of a trailing viewpoint phrase ("from my side", "as I see it", "from where I stand").
const VIEWPOINT_WORDS: &[&str] = &[
    "from",
    "as",
    "my",
    "our",
    "your",
    "me",
    "i",
    "you",
    "we",
    "side",
    "view",
    "viewpoint",
    "perspective",
    "angle",
    "point",
    "of",
    "here",
    "where",
    "stand",
    "standing",
    "am",
    "sit",
    "see",
    "it",
    "look",
    "looking",
    "at",
    "seen",
    "the",
    "camera",
    "viewer",
    "position",
    "is",
    "are",
    "this",
    "end",
];

/// Drops a trailing viewpoint phrase from a reference ("the bowl from my side" -> "the bowl"):
/// the relations are the viewer's already. It starts at "from" or "as" and holds only
/// viewpoint words, one of them a viewer or a view.
fn strip_viewpoint(reference: &mut Vec<String>) {
    let Some(start) = (1..reference.len()).find(|&k| {
        matches!(reference[k].as_str(), "from" | "as")
            && reference[k..]
                .iter()
                .all(|x| VIEWPOINT_WORDS.contains(&x.as_str()))
            && reference[k + 1..].iter().any(|x| {
                matches!(
                    x.as_str(),
                    "my" | "me"
                        | "i"
                        | "you"
                        | "your"
                        | "we"
                        | "our"
                        | "here"
                        | "camera"
                        | "viewer"
                )
            })
    }) else {
        return;
    };
    reference.truncate(start);
}

/// "left or right of", "on or beside": the command offers a choice of relations.
fn offers_a_choice(w: &[String]) -> bool {
    const DIRECTIONS: &[&str] = &[
        "left", "right", "front", "behind", "back", "top", "on", "between", "under", "above",
    ];
    w.iter().enumerate().any(|(i, t)| {
        t == "or"
            && i >= 1
            && (DIRECTIONS.contains(&w[i - 1].as_str()) || w[i - 1] == "of")
            && w[i + 1..]
                .iter()
                .take(3)
                .any(|x| DIRECTIONS.contains(&x.as_str()))
    })
}

fn leak(s: String) -> &'static str {
    // A few dozen short phrases built once per process (see `STRONG`).
    Box::leak(s.into_boxed_str())
}

static STRONG: std::sync::LazyLock<Vec<(Vec<&'static str>, Relation)>> =
    std::sync::LazyLock::new(strong_phrases);

const WEAK_PHRASES: &[&str] = &[
    "next to",
    "beside",
    "besides",
    "alongside",
    "near",
    "by",
    "close to",
    "nearby",
    "adjacent to",
];

/// Words dropped from the start of the movable phrase (verbs, politeness, fillers).
const LEADING_FILLER: &[&str] = &[
    "please",
    "could",
    "can",
    "would",
    "will",
    "you",
    "kindly",
    "now",
    "go",
    "ahead",
    "and",
    "put",
    "place",
    "move",
    "set",
    "position",
    "bring",
    "drop",
    "lay",
    "stand",
    "relocate",
    "shift",
    "slide",
    "transfer",
    "get",
    "take",
    "i",
    "want",
    "need",
    "to",
    "it",
    "like",
    "hey",
    "ok",
    "okay",
    "so",
    "then",
    "just",
    "mind",
    "putting",
    "placing",
    "moving",
    "setting",
    "stack",
    "leave",
    "grab",
    "pick",
    "up",
    "let's",
    "lets",
    "let",
    "us",
    "me",
    "we",
    "should",
    "must",
    "do",
    "try",
    "carefully",
    "gently",
    "also",
    "finally",
    "first",
    "next",
    "quickly",
    "pls",
    "plz",
    "thanks",
    "thank",
    "robot",
    "rearrange",
    "arrange",
    "hi",
    "hello",
    "alright",
    "um",
    "uh",
    "am",
    "going",
    "gonna",
    "wanna",
    "would",
    "you'd",
    "you'll",
];
/// Words dropped from the end of the movable phrase ("the mug should end up", "so it sits").
const TRAILING_FILLER: &[&str] = &[
    "so",
    "that",
    "it",
    "is",
    "rests",
    "sits",
    "stands",
    "goes",
    "go",
    "should",
    "be",
    "end",
    "ends",
    "up",
    "down",
    "over",
    "will",
    "they",
    "are",
    "lies",
    "stays",
    "it's",
    "to",
    "and",
    "please",
    "gets",
    "get",
    "placed",
    "put",
    "moved",
    "set",
    "there",
    "somewhere",
    "ends",
    "finally",
    "which",
    "where",
    "now",
    "just",
    "right",
    "away",
];
const REFERENCE_STOP: &[&str] = &["please", "thanks", "thank", "pls", "plz", "ok", "okay"];
const PRONOUNS: &[&str] = &["it", "them", "this", "that", "one", "its", "they"];

/// Lowercase words and punctuation tokens (",", ":", ";", "?", "!", "."), with hyphens split,
/// contractions expanded and possessives split off ("bowl's" -> "bowl", "'s").
fn tokens(command: &str) -> Vec<String> {
    let lower = command.to_lowercase().replace(['’', '‘'], "'");
    let mut out = Vec::new();
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut Vec<String>| {
        if word.is_empty() {
            return;
        }
        let w = std::mem::take(word);
        let w = w.trim_matches('\'').to_string();
        match w.as_str() {
            "" => {}
            "it's" => out.extend(["it".to_string(), "is".to_string()]),
            "i'd" => out.extend(["i".to_string(), "would".to_string()]),
            "i'm" => out.extend(["i".to_string(), "am".to_string()]),
            "let's" => out.push("let's".to_string()),
            "that's" => out.extend(["that".to_string(), "is".to_string()]),
            "what's" => out.extend(["what".to_string(), "is".to_string()]),
            "don't" => out.extend(["do".to_string(), "not".to_string()]),
            _ => {
                if let Some(owner) = w.strip_suffix("'s") {
                    out.push(owner.to_string());
                    out.push("'s".to_string());
                } else if let Some(owner) = w.strip_suffix("s'") {
                    out.push(format!("{owner}s"));
                    out.push("'s".to_string());
                } else {
                    out.push(w);
                }
            }
        }
    };
    for c in lower.chars() {
        if c.is_alphanumeric() || c == '\'' {
            word.push(c);
        } else {
            flush(&mut word, &mut out);
            if matches!(c, ',' | ':' | ';' | '?' | '!' | '.' | '(' | ')') {
                out.push(c.to_string());
            }
        }
    }
    flush(&mut word, &mut out);
    // "left hand" = "left": the hand is never an object here.
    let mut merged: Vec<String> = Vec::with_capacity(out.len());
    for t in out {
        if t == "hand" && merged.last().is_some_and(|l| l == "left" || l == "right") {
            continue;
        }
        merged.push(t);
    }
    merged
}

fn is_punct(t: &str) -> bool {
    matches!(t, "," | ":" | ";" | "?" | "!" | "." | "(" | ")")
}

/// Side words after a possessive and the relation phrase they become.
fn possessive_side(after: &[String]) -> Option<(usize, &'static [&'static str])> {
    let w: Vec<&str> = after.iter().take(3).map(String::as_str).collect();
    let table: &[(&[&str], &[&str])] = &[
        (&["left", "side"], &["to", "the", "left", "of"]),
        (&["right", "side"], &["to", "the", "right", "of"]),
        (&["near", "side"], &["in", "front", "of"]),
        (&["front", "side"], &["in", "front", "of"]),
        (&["far", "side"], &["behind"]),
        (&["back", "side"], &["behind"]),
        (&["left"], &["to", "the", "left", "of"]),
        (&["right"], &["to", "the", "right", "of"]),
        (&["front"], &["in", "front", "of"]),
        (&["back"], &["behind"]),
        (&["rear"], &["behind"]),
        (&["top"], &["on", "top", "of"]),
    ];
    table
        .iter()
        .find(|(pat, _)| w.len() >= pat.len() && w[..pat.len()] == **pat)
        .map(|(pat, rel)| (pat.len(), *rel))
}

/// "on the bowl's left side" -> "to the left of the bowl": the owner phrase runs back from
/// "'s" to its determiner, and the preposition before it is dropped.
fn rewrite_possessives(t: Vec<String>) -> (Vec<String>, bool) {
    let mut t = t;
    let mut changed = false;
    while let Some(i) = t.iter().position(|x| x == "'s") {
        let Some((side_len, rel)) = possessive_side(&t[i + 1..]) else {
            t.remove(i); // "the child's mug": a possessive that is not a side
            continue;
        };
        let det = (0..i)
            .rev()
            .find(|&j| {
                matches!(t[j].as_str(), "the" | "a" | "an" | "this" | "that") || is_punct(&t[j])
            })
            .map(|j| if is_punct(&t[j]) { j + 1 } else { j })
            .unwrap_or(0);
        let prep = (det > 0
            && matches!(
                t[det - 1].as_str(),
                "on" | "at" | "to" | "by" | "toward" | "towards" | "onto"
            ))
        .then(|| det - 1)
        .unwrap_or(det);
        let owner: Vec<String> = t[det..i].to_vec();
        let mut out: Vec<String> = t[..prep].to_vec();
        out.extend(rel.iter().map(|s| s.to_string()));
        out.extend(owner);
        out.extend(t[i + 1 + side_len..].iter().cloned());
        t = out;
        changed = true;
    }
    (t, changed)
}

/// "the box on the left" names an object: "on the left/right" not followed by "of"/"side"
/// becomes "leftmost"/"rightmost" (unless it is a side given after a weak cue: see `side_suffix`),
/// and "at/in the front/back" becomes "frontmost"/"backmost".
fn position_modifiers(w: Vec<String>) -> Vec<String> {
    let mut out = Vec::with_capacity(w.len());
    let mut i = 0;
    while i < w.len() {
        let side = w.get(i + 2).map(String::as_str);
        let next = w.get(i + 3).map(String::as_str);
        if w[i] == "on"
            && w.get(i + 1).is_some_and(|x| x == "the")
            && matches!(side, Some("left" | "right"))
            && !matches!(next, Some("of" | "side"))
        {
            out.push(format!("{}most", side.unwrap_or_default()));
            i += 3;
        } else if matches!(w[i].as_str(), "at" | "in")
            && w.get(i + 1).is_some_and(|x| x == "the")
            && matches!(side, Some("front" | "back"))
            && !matches!(next, Some("of" | "side"))
        {
            // "the yellow one at the front": the object nearest the viewer.
            out.push(format!("{}most", side.unwrap_or_default()));
            i += 3;
        } else {
            out.push(w[i].clone());
            i += 1;
        }
    }
    out
}

/// A side stated after a weak cue's reference: "..., on its left", "to its right", "on the left
/// side", "leftmost" (from "on the left"). Returns (relation, tokens it takes from the end).
fn side_suffix(r: &[String]) -> Option<(Relation, usize)> {
    let n = r.len();
    let side = |w: &str| match w {
        "left" | "leftmost" => Some(Relation::LeftOf),
        "right" | "rightmost" => Some(Relation::RightOf),
        _ => None,
    };
    // Trailing "side".
    let end = if r.last().is_some_and(|w| w == "side") {
        n - 1
    } else {
        n
    };
    if end == 0 {
        return None;
    }
    let rel = side(&r[end - 1])?;
    let mut start = end - 1;
    // "leftmost" alone came from "on the left".
    if r[end - 1].ends_with("most") {
        return Some((rel, n - start));
    }
    if start >= 1
        && matches!(
            r[start - 1].as_str(),
            "the" | "its" | "their" | "his" | "her"
        )
    {
        start -= 1;
    }
    if start >= 1 && matches!(r[start - 1].as_str(), "on" | "to" | "at") {
        start -= 1;
    } else {
        return None;
    }
    Some((rel, n - start))
}

/// Drops filler from both ends of a phrase; `None` if nothing is left.
fn trim_phrase(words: &[String], leading: &[&str], trailing: &[&str]) -> Vec<String> {
    let mut s = 0;
    let mut e = words.len();
    while s < e && (leading.contains(&words[s].as_str()) || is_punct(&words[s])) {
        s += 1;
    }
    while e > s && (trailing.contains(&words[e - 1].as_str()) || is_punct(&words[e - 1])) {
        e -= 1;
    }
    words[s..e].to_vec()
}

fn has_content(words: &[String]) -> bool {
    words.iter().any(|w| {
        !is_punct(w) && !super::DETERMINERS.contains(&w.as_str()) && !PRONOUNS.contains(&w.as_str())
    })
}

/// The movable phrase of the words before a cue: the last clause with an object in it ("take
/// the mug and put it ..." names the mug in its first clause; "leave it ...: the juice" after).
fn movable_phrase(head: &[String], after: &[String]) -> Vec<String> {
    let clauses: Vec<&[String]> = head
        .split(|w| is_punct(w) || matches!(w.as_str(), "and" | "then"))
        .collect();
    let trimmed: Vec<Vec<String>> = clauses
        .iter()
        .map(|c| trim_phrase(c, LEADING_FILLER, TRAILING_FILLER))
        .collect();
    if let Some(c) = trimmed.iter().rev().find(|c| has_content(c)) {
        return c.clone();
    }
    // A pronoun whose object comes after a colon: "leave it at the plate's right: the juice".
    if let Some(colon) = after.iter().position(|w| w == ":") {
        let tail = trim_phrase(&after[colon + 1..], LEADING_FILLER, TRAILING_FILLER);
        if has_content(&tail) {
            return tail;
        }
    }
    Vec::new()
}

fn join(w: &[String]) -> String {
    w.iter()
        .filter(|t| !is_punct(t))
        .cloned()
        .collect::<Vec<_>>()
        .join(" ")
}

/// Every cue in the words: (start, length, cue, its text), longest at each start.
fn cues(w: &[String]) -> Vec<(usize, usize, Cue, String)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < w.len() {
        let matches_at = |p: &[&str]| {
            i + p.len() <= w.len() && w[i..i + p.len()].iter().zip(p).all(|(a, b)| a == b)
        };
        if let Some((p, rel)) = STRONG.iter().find(|(p, _)| matches_at(p)) {
            if !(p.len() == 1 && names_a_side(&w[i + 1..])) {
                out.push((i, p.len(), Cue::Strong(*rel), p.join(" ")));
                i += p.len();
                continue;
            }
        }
        if let Some(p) = WEAK_PHRASES
            .iter()
            .map(|p| p.split(' ').collect::<Vec<_>>())
            .filter(|p| matches_at(p))
            .max_by_key(|p| p.len())
        {
            out.push((i, p.len(), Cue::Weak, p.join(" ")));
            i += p.len();
            continue;
        }
        i += 1;
    }
    out
}

/// "on its right", "on the left side" (no "of"): a side given after a weak cue, not "on" (on
/// top of) "its right".
fn names_a_side(after: &[String]) -> bool {
    let mut k = 0;
    if after
        .get(k)
        .is_some_and(|w| matches!(w.as_str(), "the" | "its" | "their"))
    {
        k += 1;
    }
    let side = after
        .get(k)
        .is_some_and(|w| matches!(w.as_str(), "left" | "right" | "leftmost" | "rightmost"));
    if !side {
        return false;
    }
    k += 1;
    if after.get(k).is_some_and(|w| w == "side") {
        k += 1;
    }
    !after.get(k).is_some_and(|w| w == "of")
}

fn inverse(r: Relation) -> Option<Relation> {
    use Relation::*;
    match r {
        LeftOf => Some(RightOf),
        RightOf => Some(LeftOf),
        InFrontOf => Some(Behind),
        Behind => Some(InFrontOf),
        OnTopOf | Between => None,
    }
}

/// "<movable> so [that] <reference> is <relation> it": the relation as stated from the
/// reference, inverted. `w` after possessives.
fn inverted_reading(w: &[String]) -> Option<Reading> {
    let so = w.iter().position(|x| x == "so")?;
    let mut k = so + 1;
    if w.get(k).is_some_and(|x| x == "that") {
        k += 1;
    }
    let verbs = [
        "is", "are", "ends", "sits", "stands", "lies", "stays", "will", "would", "remains",
    ];
    let verb = (k..w.len()).find(|&j| verbs.contains(&w[j].as_str()))?;
    let subject = trim_phrase(&w[k..verb], &[], &[]);
    if !has_content(&subject) {
        return None; // "so it is ...": the movable's own relation, the normal reading
    }
    let mut rest: Vec<String> = w[verb + 1..]
        .iter()
        .skip_while(|x| matches!(x.as_str(), "up" | "be" | "end" | "now" | "then"))
        .cloned()
        .collect();
    while rest
        .last()
        .is_some_and(|x| is_punct(x) || REFERENCE_STOP.contains(&x.as_str()))
    {
        rest.pop();
    }
    // "on its right [side]" / "to their left" / "in front of it" / "under it".
    let object_words = ["it", "them", "its", "their"];
    let side_of = |rest: &[String]| -> Option<Relation> {
        let r: Vec<&str> = rest.iter().map(String::as_str).collect();
        let has_obj = r.iter().any(|x| object_words.contains(x));
        if !has_obj {
            return None;
        }
        let text = r.join(" ");
        let rel = if text.contains("left") {
            Relation::LeftOf
        } else if text.contains("right") {
            Relation::RightOf
        } else if text.contains("in front") || text.contains("before") || text.contains("near side")
        {
            Relation::InFrontOf
        } else if text.contains("behind") || text.contains("back") || text.contains("far side") {
            Relation::Behind
        } else if ["under", "below", "beneath", "underneath"]
            .iter()
            .any(|u| r.contains(u))
        {
            return Some(Relation::OnTopOf); // the reference under it: the movable on top
        } else {
            return None;
        };
        inverse(rel)
    };
    let relation = side_of(&rest)?;
    let head = movable_phrase(&w[..so], &[]);
    if !has_content(&head) {
        return None;
    }
    Some(Reading {
        movable: join(&head),
        references: vec![join(&subject)],
        relation,
        score: 0.9,
        why: format!(
            "stated from the reference (\"so {} ...\"), inverted",
            join(&subject)
        ),
    })
}

/// Every reading of a command, best first (an empty list: no relation found).
pub fn readings(command: &str) -> Result<Vec<Reading>, super::LanguageError> {
    use super::LanguageError;
    if command.len() > super::MAX_COMMAND_BYTES {
        return Err(LanguageError::TooLong {
            bytes: command.len(),
            max: super::MAX_COMMAND_BYTES,
        });
    }
    let raw = tokens(command);
    if raw.iter().all(|t| is_punct(t)) {
        return Err(LanguageError::Empty);
    }
    let (w, possessive) = rewrite_possessives(normalise_words(raw));
    let choice = offers_a_choice(&w);
    let w = position_modifiers(w);
    let mut out = Vec::new();
    if let Some(r) = inverted_reading(&w) {
        out.push(r);
    }
    let found = cues(&w);
    let strong_count = found
        .iter()
        .filter(|c| matches!(c.2, Cue::Strong(_)))
        .count();
    let mut first_error: Option<LanguageError> = None;
    for (start, len, cue, text) in &found {
        // A weak word is an anchor inside an object phrase when a strong cue exists.
        if *cue == Cue::Weak && strong_count > 0 {
            continue;
        }
        // The movable is named before every relation phrase: "put the mug behind the bowl and
        // to the right of the plate" moves "the mug" in both readings, which then compete.
        let head_end = found
            .iter()
            .find(|c| matches!(c.2, Cue::Strong(_)) && c.0 < *start)
            .map_or(*start, |c| c.0);
        let head = movable_phrase(&w[..head_end], &w[start + len..]);
        if !has_content(&head) {
            first_error.get_or_insert(LanguageError::NoMovable(command.to_string(), text.clone()));
            continue;
        }
        // The reference runs to the next punctuation (or a colon-introduced movable), or to the
        // next strong cue: "left of the bowl and behind the plate" are two readings that
        // compete, not one reference "the bowl and behind the plate".
        let next_strong = found
            .iter()
            .find(|c| c.0 > *start && matches!(c.2, Cue::Strong(_)))
            .map(|c| c.0 - (start + len));
        let tail: Vec<String> = w[start + len..].to_vec();
        let stop = tail
            .iter()
            .position(|t| is_punct(t) && t != "(")
            .unwrap_or(tail.len())
            .min(next_strong.unwrap_or(usize::MAX));
        let mut reference: Vec<String> = tail[..stop]
            .iter()
            .take_while(|t| !REFERENCE_STOP.contains(&t.as_str()))
            .cloned()
            .collect();
        strip_viewpoint(&mut reference);
        let after: Vec<String> = tail[stop..].to_vec();
        let mut score: f32 = 0.95;
        let mut why = format!("\"{text}\"");
        let relation = match cue {
            Cue::Strong(r) => *r,
            Cue::Weak => {
                // The side, if the command gives it after the reference.
                let after_words: Vec<String> =
                    after.iter().filter(|t| !is_punct(t)).cloned().collect();
                let trimmed_after =
                    trim_phrase(&after_words, &["and", "then", "just"], REFERENCE_STOP);
                // In the reference phrase ("next to the bowl on the left"), or the whole of
                // what follows it ("next to the bowl, on its right").
                let side = side_suffix(&reference)
                    .inspect(|(_, n)| reference.truncate(reference.len() - n))
                    .or_else(|| {
                        side_suffix(&trimmed_after).filter(|(_, n)| *n == trimmed_after.len())
                    });
                if let Some((rel, _)) = side {
                    score = 0.8;
                    why = format!("\"{text}\", side given after the reference");
                    rel
                } else {
                    // Left or right: both readings, neither confident.
                    let reference = trim_phrase(&reference, &[], TRAILING_FILLER);
                    if has_content(&reference) {
                        for rel in [Relation::LeftOf, Relation::RightOf] {
                            out.push(Reading {
                                movable: join(&head),
                                references: vec![join(&reference)],
                                relation: rel,
                                score: 0.4,
                                why: format!("\"{text}\" does not say which side"),
                            });
                        }
                    }
                    continue;
                }
            }
        };
        if possessive {
            score = score.min(0.92);
        }
        if choice {
            score = score.min(0.4);
            why.push_str(", but the command offers a choice (\"or\")");
        }

        // A trailing side phrase agreeing with a strong cue ("before the bowl, on the near side").
        let after_text = join(&after);
        let disagrees = match relation {
            Relation::InFrontOf => {
                after_text.contains("far side") || after_text.contains("back side")
            }
            Relation::Behind => {
                after_text.contains("near side") || after_text.contains("front side")
            }
            _ => false,
        };
        if disagrees {
            score = 0.4;
            why.push_str(", but the side stated after it disagrees");
        }
        let references: Vec<Vec<String>> = if relation == Relation::Between {
            let parts: Vec<Vec<String>> = reference
                .split(|t| t == "and")
                .map(|p| trim_phrase(p, &[], TRAILING_FILLER))
                .filter(|p| has_content(p))
                .collect();
            if parts.len() != 2 {
                first_error.get_or_insert(LanguageError::BetweenNeedsTwo(command.to_string()));
                continue;
            }
            parts
        } else {
            let r = trim_phrase(&reference, &[], TRAILING_FILLER);
            if !has_content(&r) {
                first_error.get_or_insert(LanguageError::NoReference(
                    command.to_string(),
                    text.clone(),
                ));
                continue;
            }
            // "to the left of the bowl and the plate": two objects for a one-object relation.
            if r.iter().any(|t| t == "and") {
                score = score.min(0.3);
                why.push_str(", but it names two references for a one-reference relation");
            }
            vec![r]
        };
        // Relation words left in a reference mean another cue was probably meant.
        let suspicious = references.iter().flatten().any(|t| {
            matches!(
                t.as_str(),
                "side" | "top" | "front" | "back" | "far" | "left" | "right"
            )
        });
        if suspicious {
            score *= 0.5;
            why.push_str(", with relation words left in the reference");
        }
        out.push(Reading {
            movable: join(&head),
            references: references.iter().map(|r| join(r)).collect(),
            relation,
            score,
            why,
        });
    }
    if out.is_empty() {
        return Err(first_error.unwrap_or_else(|| LanguageError::NoRelation(command.to_string())));
    }
    out.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn best(s: &str) -> (String, Vec<String>, Relation) {
        let r = readings(s).unwrap().remove(0);
        (r.movable, r.references, r.relation)
    }

    #[test]
    fn possessives_become_relations_of_their_owner() {
        assert_eq!(
            best("The mug should end up on the bowl's left-hand side."),
            ("the mug".into(), vec!["the bowl".into()], Relation::LeftOf)
        );
        assert_eq!(
            best("put the juice at the plate's right"),
            (
                "the juice".into(),
                vec!["the plate".into()],
                Relation::RightOf
            )
        );
    }

    /// Regression: "on the far side of the popcorn" was parsed as ON TOP OF "the far side of the
    /// popcorn" and run without a word of doubt.
    #[test]
    fn on_the_far_side_is_behind_not_on_top() {
        assert_eq!(
            best("put the juice on the far side of the popcorn").2,
            Relation::Behind
        );
        assert_eq!(
            best("put the chips on the cheese's left-hand side").2,
            Relation::LeftOf
        );
    }

    #[test]
    fn relations_stated_from_the_reference_are_inverted() {
        assert_eq!(
            best("shift the mug so that the bowl is on its right"),
            ("the mug".into(), vec!["the bowl".into()], Relation::LeftOf)
        );
        assert_eq!(
            best("place the mug so that the plate is under it").2,
            Relation::OnTopOf
        );
    }

    #[test]
    fn the_viewer_as_anchor() {
        assert_eq!(
            best("put the mug between me and the bowl").2,
            Relation::InFrontOf
        );
        assert_eq!(
            best("put the mug closer to me than the bowl").2,
            Relation::InFrontOf
        );
        assert_eq!(
            best("put the mug further from the camera than the bowl").2,
            Relation::Behind
        );
    }

    #[test]
    fn weak_cues_give_two_unconfident_readings_unless_a_side_is_given() {
        let r = readings("put the mug next to the bowl").unwrap();
        assert!(r.iter().all(|r| r.score < CONFIDENT_SCORE), "{r:?}");
        assert_eq!(
            best("put the mug next to the bowl, on its right").2,
            Relation::RightOf
        );
        assert_eq!(
            best("put the mug next to the bowl on the left").2,
            Relation::LeftOf
        );
    }

    #[test]
    fn run_together_and_derived_relation_words_read_as_their_parts() {
        for (cmd, rel) in [
            ("put the mug infront of the bowl", Relation::InFrontOf),
            ("put the mug ontop of the bowl", Relation::OnTopOf),
            (
                "put the mug on the lefthand side of the bowl",
                Relation::LeftOf,
            ),
            ("put the mug on the backside of the bowl", Relation::Behind),
            ("put the mug rightward of the bowl", Relation::RightOf),
            ("put the mug rearwards of the bowl", Relation::Behind),
            ("put the mug frontward of the bowl", Relation::InFrontOf),
            ("put the mug to the rear of the bowl", Relation::Behind),
            ("put the mug beyond the bowl", Relation::Behind),
            (
                "put the mug betwixt the bowl and the plate",
                Relation::Between,
            ),
            (
                "put the mug on the upper side of the plate",
                Relation::OnTopOf,
            ),
        ] {
            assert_eq!(best(cmd).2, rel, "{cmd}");
        }
        // Lexicon words that look like two parts stay whole.
        assert_eq!(best("put the mug onto the plate").2, Relation::OnTopOf);
        assert_eq!(best("put the mug behind the plate").2, Relation::Behind);
    }

    #[test]
    fn any_light_preposition_and_side_noun_build_a_direction_phrase() {
        for (cmd, rel) in [
            (
                "place the mug at the left edge of the bowl",
                Relation::LeftOf,
            ),
            (
                "put the mug by the front edge of the bowl",
                Relation::InFrontOf,
            ),
            ("put the mug by the back edge of the bowl", Relation::Behind),
            (
                "set the mug along the right flank of the bowl",
                Relation::RightOf,
            ),
            ("put the mug in the back of the bowl", Relation::Behind),
        ] {
            let (_, refs, got) = best(cmd);
            assert_eq!((got, refs), (rel, vec!["the bowl".to_string()]), "{cmd}");
        }
    }

    #[test]
    fn the_side_named_by_the_viewer_is_front_or_behind() {
        let (_, refs, rel) = best("put the mug on the side of the bowl facing me");
        assert_eq!(
            (rel, refs),
            (Relation::InFrontOf, vec!["the bowl".to_string()])
        );
        assert_eq!(
            best("put the mug on the side of the bowl away from the camera").2,
            Relation::Behind
        );
        assert_eq!(
            best("put the mug towards me from the bowl").2,
            Relation::InFrontOf
        );
        let (_, refs, rel) = best("place the mug on the side of the bowl that faces me");
        assert_eq!(
            (rel, refs),
            (Relation::InFrontOf, vec!["the bowl".to_string()])
        );
    }

    #[test]
    fn a_trailing_viewpoint_is_not_part_of_the_reference() {
        for cmd in [
            "put the mug to the right of the bowl from my side",
            "put the mug to the right of the bowl as I see it",
            "put the mug to the right of the bowl from where I stand",
            "put the mug to the right of the bowl from the camera's point of view",
        ] {
            let r = readings(cmd).unwrap().remove(0);
            assert_eq!(r.references, vec!["the bowl".to_string()], "{cmd}");
            assert!(r.score >= CONFIDENT_SCORE, "{cmd}: {r:?}");
        }
    }

    #[test]
    fn a_choice_or_two_relations_are_never_confident() {
        for cmd in [
            "put the mug to the left or the right of the bowl",
            "put the mug to the left of the bowl and behind the plate",
            "put the mug in front of or behind the bowl",
            "put the mug behind the bowl and to the right of the plate",
        ] {
            let r = readings(cmd).unwrap();
            let confident: Vec<&Reading> =
                r.iter().filter(|r| r.score >= CONFIDENT_SCORE).collect();
            let rival = confident
                .iter()
                .any(|x| x.relation != confident[0].relation);
            assert!(confident.is_empty() || rival, "{cmd}: {r:?}");
        }
    }
}
