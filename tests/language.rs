//! Grounding commands on a scene: labels, synonyms, colours, sizes, and the errors.

use crate::common;

use sport_viz::language::{ground, LanguageError};
use sport_viz::relation::Relation;

#[test]
fn grounds_by_label_synonym_colour_and_size() {
    let scene = common::kitchen_scene();
    let g = ground(&scene, "put the small red mug to the left of the blue bowl").unwrap();
    assert_eq!(
        (g.movable_id, g.reference_ids.clone(), g.parsed.relation),
        (1, vec![3], Relation::LeftOf)
    );
    let g = ground(&scene, "place the big cup on the dish").unwrap();
    assert_eq!(
        (g.movable_id, g.reference_ids.clone(), g.parsed.relation),
        (2, vec![4], Relation::OnTopOf)
    );
    let g = ground(
        &scene,
        "Could you move the bowl between the plate and the larger mug, please?",
    )
    .unwrap();
    assert_eq!((g.movable_id, g.reference_ids), (3, vec![4, 2]));
}

#[test]
fn ambiguous_phrase_lists_the_candidates() {
    let scene = common::kitchen_scene();
    let err = ground(&scene, "put the red mug behind the bowl").unwrap_err();
    assert!(matches!(err, LanguageError::Ambiguous { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("red mug (id 1)") && msg.contains("red mug (id 2)"),
        "{msg}"
    );
}

#[test]
fn unknown_object_lists_the_scene() {
    let scene = common::kitchen_scene();
    let err = ground(&scene, "put the spicy chips on the plate").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("spicy chips")
            && msg.contains("blue bowl (id 3)")
            && msg.contains("white plate (id 4)"),
        "{msg}"
    );
    // A colour that no object of that kind has is unknown too.
    assert!(matches!(
        ground(&scene, "put the green bowl on the plate"),
        Err(LanguageError::Unknown { .. })
    ));
}

#[test]
fn moving_an_object_relative_to_itself_is_an_error() {
    let scene = common::kitchen_scene();
    assert!(matches!(
        ground(&scene, "put the bowl left of the bowl"),
        Err(LanguageError::SelfReference(_))
    ));
}

#[test]
fn clutter_phrases_pick_the_object_nearest_the_anchor() {
    let scene = common::kitchen_scene();
    // Mug 1 is at (-0.2, 0), mug 2 at (0.2, 0.1); the plate at (0.1, -0.15), the bowl at (0, 0).
    let g = ground(&scene, "put the mug near the plate behind the bowl").unwrap();
    assert_eq!((g.movable_id, g.reference_ids.clone()), (2, vec![3]));
    let g = ground(&scene, "put the cup next to the blue bowl on the plate").unwrap();
    // Both mugs are 0.2 m and ~0.22 m from the bowl: mug 1 is nearer.
    assert_eq!((g.movable_id, g.reference_ids), (1, vec![4]));
    assert!(matches!(
        ground(&scene, "put the mug near the spaceship on the plate"),
        Err(LanguageError::Unknown { .. })
    ));
}

/// Captured scenes have no labels: superlatives of height and of position (as the camera sees
/// the table) pick one object out.
#[test]
fn grounds_by_height_and_position_superlatives() {
    let scene = common::kitchen_scene();
    // Camera at y = -0.6 looking at the origin: +x is right, +y is away from the viewer.
    let g = |cmd: &str| ground(&scene, cmd).unwrap().movable_id;
    assert_eq!(
        g("put the tallest object behind the bowl"),
        2,
        "mug 2 is 10 cm tall"
    );
    assert_eq!(
        g("put the shortest thing behind the bowl"),
        4,
        "the plate is lowest"
    );
    assert_eq!(g("move the leftmost mug right of the bowl"), 1);
    assert_eq!(g("move the right cup left of the bowl"), 2);
    assert_eq!(
        g("put the nearest red mug behind the plate"),
        1,
        "mug 1 is at y = 0"
    );
    assert_eq!(g("put the farthest mug in front of the plate"), 2);
    assert_eq!(g("put the small cup on the left behind the bowl"), 1);
    assert_eq!(g("put the mug on the right on the plate"), 2);
    assert_eq!(
        ground(
            &scene,
            "put the mug on the left on the right side of the plate"
        )
        .unwrap()
        .parsed
        .relation,
        Relation::RightOf,
        "\"on the right side of\" stays a relation"
    );
    // Without a superlative the two mugs stay ambiguous.
    assert!(matches!(
        ground(&scene, "put the mug behind the bowl"),
        Err(LanguageError::Ambiguous { .. })
    ));
}
