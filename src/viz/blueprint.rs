//! The recordings' default layouts (blueprints): what the stock viewer shows first.

use super::rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextDocumentView, TimeSeriesView,
    Vertical,
};

/// The default layout: the scene as loaded (clouds, region, candidates, goal pose) and the
/// rapier settle replay side by side in 3D above the settle plots; on the right the camera
/// images, the verdict and parse documents and the per-candidate plot.
pub fn blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Vertical::new([
            Horizontal::new([
                Spatial3DView::new("Scene and goal")
                    .with_origin("/")
                    .with_contents(["/world/**", "/camera", "/camera/image", "/camera/image/rgb"])
                    .into(),
                Spatial3DView::new("Settle replay")
                    .with_origin("/")
                    .with_contents(["/world/table", "/world/region", "/physics/objects/**"])
                    .into(),
            ])
            .into(),
            // Each timeline's plots in one tab set, the denoising plots first: a plot view whose
            // data is on another timeline than the selected one shows an error marker, so only
            // the tab the user picks is drawn.
            Tabs::new([
                TimeSeriesView::new("Denoising")
                    .with_origin("/plots/denoise")
                    .into(),
                TimeSeriesView::new("Settle")
                    .with_origin("/physics/plots")
                    .into(),
                TimeSeriesView::new("Candidates")
                    .with_origin("/plots/candidates")
                    .into(),
            ])
            .into(),
        ])
        .with_row_shares([0.65, 0.35])
        .into(),
        Vertical::new([
            Tabs::new([
                Spatial2DView::new("Camera")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/rgb"])
                    .into(),
                Spatial2DView::new("Mask")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/mask"])
                    .into(),
                Spatial2DView::new("Depth")
                    .with_origin("/camera/image")
                    .with_contents(["/camera/image/depth"])
                    .into(),
                Spatial2DView::new("Sample density")
                    .with_origin("/density")
                    .into(),
            ])
            .into(),
            Tabs::new([
                TextDocumentView::new("Verdict")
                    .with_origin("/verdict")
                    .into(),
                TextDocumentView::new("Parse").with_origin("/parse").into(),
                TextDocumentView::new("Capture")
                    .with_origin("/capture")
                    .into(),
                TextDocumentView::new("Compare")
                    .with_origin("/compare")
                    .into(),
            ])
            .into(),
        ])
        .into(),
    ]))
}

/// The triage recording's layout: the case in 3D (scene, region, sampled goal, ground-truth
/// ghost, failure label) beside its description and the plots over `instance`.
pub fn triage_blueprint() -> Blueprint {
    Blueprint::new(Horizontal::new([
        Spatial3DView::new("Case")
            .with_origin("/triage/world")
            .into(),
        Vertical::new([
            TextDocumentView::new("Case")
                .with_origin("/triage/case")
                .into(),
            TimeSeriesView::new("Success rate so far, per relation")
                .with_origin("/triage/plots/success_rate")
                .into(),
            TimeSeriesView::new("Cases so far, per kind")
                .with_origin("/triage/plots/cases")
                .into(),
        ])
        .into(),
    ]))
}
