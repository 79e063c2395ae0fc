//! Triage at the scale of an evaluation: what `eval --triage DIR` writes besides one recording
//! per failure. [`Case`] is one instance to show (a failure, or every instance with
//! `--triage-all`); [`write_report`] writes `DIR/index.html` (static: no server, no scripts;
//! counts by relation and failure kind, and per case a top-down thumbnail drawn by
//! [`thumbnail_png`], the instruction, the margins and a link to its recording) and
//! `DIR/summary.md` for CI logs. The triage recording itself is [`crate::viz::write_triage`].

use crate::geometry::{Pose3, Vec3};
use crate::scene::Scene;
use std::path::Path;

/// One instance of the triage: its scene, what the sampler chose and what the dataset knows.
#[derive(Debug, Clone)]
pub struct Case {
    pub index: u64,
    pub relation: &'static str,
    pub instruction: String,
    /// The outcome ("wrong-region", "collision", ..., or "success" with `--triage-all`).
    pub kind: &'static str,
    pub success: bool,
    pub detail: String,
    pub scene: Scene,
    pub movable_id: u16,
    /// The relation's region outline (world frame), where it could be computed.
    pub region: Vec<Vec3>,
    /// The sampled goal pose (none when the run stopped before sampling).
    pub goal: Option<Pose3>,
    /// The dataset's ground-truth goal: a valid placement the generator found.
    pub truth_goal: Option<Pose3>,
    /// The relation's signed margin at the sampled pose, metres (positive inside).
    pub margin_m: Option<f32>,
    pub penetration_m: Option<f32>,
    /// The per-case recording's file name in the triage folder.
    pub recording: Option<String>,
}

/// Colours of the thumbnails and the triage recording, one per meaning.
pub const REGION_RGB: [u8; 3] = [255, 215, 0];
pub const GOAL_RGB: [u8; 3] = [230, 40, 40];
pub const TRUTH_RGB: [u8; 3] = [40, 200, 80];

/// The colour of a failure kind (the triage recording's label and the report's badges).
pub fn kind_rgb(kind: &str) -> [u8; 3] {
    match kind {
        "success" => [40, 170, 70],
        "wrong-region" => [230, 120, 20],
        "collision" => [220, 40, 40],
        "unstable" => [160, 60, 200],
        "others-displaced" => [40, 120, 220],
        "wrong-parse" | "grounding-failed" => [120, 120, 120],
        _ => [90, 90, 90],
    }
}

/// A top-down canvas over a scene's table (world x to the right, y up: the viewer at the
/// bottom), with a margin around it. Used for the triage thumbnails and the density image.
pub struct TopDown {
    pub width: usize,
    pub height: usize,
    scale: f32,
    x0: f32,
    y1: f32,
    pub pixels: Vec<[u8; 3]>,
}

impl TopDown {
    /// A canvas `width` pixels wide, the table drawn on a dark background.
    pub fn new(table: &crate::scene::Table, width: u32) -> TopDown {
        let [tx, ty] = table.size_m.map(|s| s / 2.0);
        let margin = 0.08;
        let (x0, x1, y0, y1) = (-tx - margin, tx + margin, -ty - margin, ty + margin);
        let scale = width as f32 / (x1 - x0);
        let height = ((y1 - y0) * scale).ceil().max(1.0) as usize;
        let mut c = TopDown {
            width: width as usize,
            height,
            scale,
            x0,
            y1,
            pixels: vec![[48u8, 50, 56]; width as usize * height],
        };
        c.fill(
            &[[-tx, -ty], [tx, -ty], [tx, ty], [-tx, ty]],
            [205, 200, 190],
        );
        c
    }

    fn to_px(&self, p: [f32; 2]) -> [f32; 2] {
        [(p[0] - self.x0) * self.scale, (self.y1 - p[1]) * self.scale]
    }

    /// World (x, y) of pixel (u, v)'s centre.
    pub fn world_of(&self, u: usize, v: usize) -> [f32; 2] {
        [
            self.x0 + (u as f32 + 0.5) / self.scale,
            self.y1 - (v as f32 + 0.5) / self.scale,
        ]
    }

    /// Fills a convex polygon (world x, y).
    pub fn fill(&mut self, poly: &[[f32; 2]], rgb: [u8; 3]) {
        let px: Vec<[f32; 2]> = poly.iter().map(|p| self.to_px(*p)).collect();
        if px.len() < 3 {
            return;
        }
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in &px {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        let inside = |q: [f32; 2]| {
            let mut sign = 0.0f32;
            for i in 0..px.len() {
                let (a, b) = (px[i], px[(i + 1) % px.len()]);
                let c = (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]);
                if c != 0.0 {
                    if sign != 0.0 && c.signum() != sign {
                        return false;
                    }
                    sign = c.signum();
                }
            }
            true
        };
        let (w, h) = (self.width, self.height);
        for v in (lo[1].max(0.0) as usize)..(hi[1].ceil().min(h as f32) as usize) {
            for u in (lo[0].max(0.0) as usize)..(hi[0].ceil().min(w as f32) as usize) {
                if inside([u as f32 + 0.5, v as f32 + 0.5]) {
                    self.pixels[v * w + u] = rgb;
                }
            }
        }
    }

    /// A line `thick` pixels wide between world points.
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], rgb: [u8; 3], thick: i64) {
        let (a, b) = (self.to_px(a), self.to_px(b));
        let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).max(1);
        let (w, h) = (self.width as i64, self.height as i64);
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let (u, v) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
            for du in -thick / 2..=thick / 2 {
                for dv in -thick / 2..=thick / 2 {
                    let (uu, vv) = (u as i64 + du, v as i64 + dv);
                    if uu >= 0 && vv >= 0 && uu < w && vv < h {
                        self.pixels[(vv * w + uu) as usize] = rgb;
                    }
                }
            }
        }
    }

    /// A closed outline.
    pub fn outline(&mut self, poly: &[[f32; 2]], rgb: [u8; 3], thick: i64) {
        for i in 0..poly.len() {
            self.line(poly[i], poly[(i + 1) % poly.len()], rgb, thick);
        }
    }

    /// An open polyline (a region outline, world frame).
    pub fn polyline(&mut self, points: &[Vec3], rgb: [u8; 3], thick: i64) {
        for pair in points.windows(2) {
            self.line([pair[0].x, pair[0].y], [pair[1].x, pair[1].y], rgb, thick);
        }
    }

    pub fn png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut writer = enc.write_header()?;
            let flat: Vec<u8> = self.pixels.iter().flatten().copied().collect();
            writer.write_image_data(&flat)?;
        }
        Ok(out)
    }
}

/// The footprint (convex hull of the mesh's vertices seen from above) of a mesh at a pose.
pub fn footprint(mesh: &crate::geometry::Mesh, pose: &Pose3) -> Vec<[f32; 2]> {
    let pts: Vec<[f32; 2]> = mesh
        .vertices
        .iter()
        .map(|v| {
            let p = *pose * *v;
            [p.x, p.y]
        })
        .collect();
    crate::geometry::convex_hull_2d(&pts)
}

/// A canvas with every object's footprint in its colour (`dim` darker: the one to move).
pub fn scene_canvas(scene: &Scene, width: u32, dim: Option<u16>) -> TopDown {
    let mut c = TopDown::new(&scene.table, width);
    for o in &scene.objects {
        let rgb = if Some(o.id) == dim {
            o.color_rgb.map(|v| (v as u16 * 2 / 3) as u8)
        } else {
            o.color_rgb
        };
        c.fill(&footprint(&o.mesh, &o.world_from_object), rgb);
    }
    c
}

/// A top-down picture of a case: the table, every object's footprint in its colour, the region
/// outline (yellow), the ground-truth goal (green outline) and the sampled goal (red outline),
/// the viewer at the bottom. PNG bytes, `width` pixels wide.
pub fn thumbnail_png(case: &Case, width: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut c = scene_canvas(&case.scene, width, Some(case.movable_id));
    c.polyline(&case.region, REGION_RGB, 2);
    if let Some(m) = case.scene.object(case.movable_id) {
        if let Some(g) = &case.truth_goal {
            c.outline(&footprint(&m.mesh, g), TRUTH_RGB, 2);
        }
        if let Some(g) = &case.goal {
            c.outline(&footprint(&m.mesh, g), GOAL_RGB, 3);
        }
    }
    c.png()
}

/// The density of candidate positions over the table (a Gaussian kernel of `sigma_m`), shaded
/// from the table's colour to red over the scene's footprints, with the region outline and
/// each candidate as a dot (green: accepted, white: not). RGB pixels and size.
pub fn density_image(
    scene: &Scene,
    movable_id: u16,
    region: &[Vec3],
    candidates: &[([f32; 3], bool)],
    width: u32,
    sigma_m: f32,
) -> TopDown {
    let mut c = scene_canvas(scene, width, Some(movable_id));
    let mut density = vec![0.0f32; c.width * c.height];
    let two_s2 = 2.0 * sigma_m * sigma_m;
    for v in 0..c.height {
        for u in 0..c.width {
            let [x, y] = c.world_of(u, v);
            density[v * c.width + u] = candidates
                .iter()
                .map(|(p, _)| (-((p[0] - x).powi(2) + (p[1] - y).powi(2)) / two_s2).exp())
                .sum();
        }
    }
    let peak = density.iter().copied().fold(0.0f32, f32::max).max(1e-9);
    for (px, d) in c.pixels.iter_mut().zip(&density) {
        let a = (d / peak).sqrt().min(1.0) * 0.85;
        let hot = [220.0, 30.0, 30.0];
        *px = [0, 1, 2].map(|i| (px[i] as f32 * (1.0 - a) + hot[i] * a) as u8);
    }
    c.polyline(region, REGION_RGB, 2);
    for (p, accepted) in candidates {
        let rgb = if *accepted {
            TRUTH_RGB
        } else {
            [255, 255, 255]
        };
        c.line([p[0], p[1]], [p[0], p[1]], rgb, 3);
    }
    c
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Counts of cases per (relation, kind), in a stable order.
fn counts(cases: &[Case]) -> (Vec<&'static str>, Vec<&'static str>, Vec<Vec<usize>>) {
    let relations: Vec<&'static str> = crate::relation::Relation::ALL
        .iter()
        .map(|r| r.as_str())
        .collect();
    let mut kinds: Vec<&'static str> = cases.iter().map(|c| c.kind).collect();
    kinds.sort();
    kinds.dedup();
    let table = relations
        .iter()
        .map(|r| {
            kinds
                .iter()
                .map(|k| {
                    cases
                        .iter()
                        .filter(|c| c.relation == *r && c.kind == *k)
                        .count()
                })
                .collect()
        })
        .collect();
    (relations, kinds, table)
}

/// Writes `index.html`, `summary.md` and `thumbs/NNNNN.png` into `dir` (each file atomically).
/// `header` is one line about the evaluation (sampler, instances, rates).
pub fn write_report(dir: &Path, cases: &[Case], header: &str) -> std::io::Result<()> {
    let thumbs = dir.join("thumbs");
    std::fs::create_dir_all(&thumbs)?;
    let (relations, kinds, table) = counts(cases);
    let mut html = String::from(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>sport-viz triage</title>\n<style>\
         body{font-family:sans-serif;margin:1.5em;background:#fafafa}table{border-collapse:collapse}\
         td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}.case{display:inline-block;\
         vertical-align:top;width:300px;margin:6px;padding:6px;background:#fff;border:1px solid #ddd}\
         .kind{color:#fff;padding:1px 5px;border-radius:3px}img{width:288px}</style></head><body>\n",
    );
    html.push_str(&format!(
        "<h1>Triage</h1>\n<p>{}</p>\n",
        html_escape(header)
    ));
    html.push_str("<p>Thumbnails: table from above, viewer at the bottom; objects in their colours (the one to move darker), the relation's region in yellow, the dataset's valid goal in green, the sampled goal in red.</p>\n");
    html.push_str("<h2>Cases by relation and kind</h2>\n<table><tr><th>relation</th>");
    for k in &kinds {
        html.push_str(&format!("<th>{k}</th>"));
    }
    html.push_str("</tr>\n");
    for (r, row) in relations.iter().zip(&table) {
        html.push_str(&format!("<tr><th>{r}</th>"));
        for n in row {
            html.push_str(&format!("<td>{n}</td>"));
        }
        html.push_str("</tr>\n");
    }
    html.push_str("</table>\n<h2>Cases</h2>\n");
    let mut md = format!("# Triage\n\n{header}\n\n| relation |");
    for k in &kinds {
        md.push_str(&format!(" {k} |"));
    }
    md.push_str(&format!("\n|---|{}\n", "---|".repeat(kinds.len())));
    for (r, row) in relations.iter().zip(&table) {
        md.push_str(&format!("| {r} |"));
        for n in row {
            md.push_str(&format!(" {n} |"));
        }
        md.push('\n');
    }
    md.push_str("\n| instance | relation | kind | margin (mm) | instruction | recording |\n|---|---|---|---|---|---|\n");
    for c in cases {
        let thumb = format!("thumbs/{:05}.png", c.index);
        crate::util::write_atomic(
            &dir.join(&thumb),
            &thumbnail_png(c, 288).map_err(std::io::Error::other)?,
        )?;
        let [r, g, b] = kind_rgb(c.kind);
        let margin = c
            .margin_m
            .map(|m| format!("{:+.1} mm", m * 1e3))
            .unwrap_or_else(|| "—".into());
        let pen = c
            .penetration_m
            .map(|m| format!("{:.1} mm", m * 1e3))
            .unwrap_or_else(|| "—".into());
        let link = c
            .recording
            .as_ref()
            .map(|f| format!("<a href=\"{0}\">{0}</a>", html_escape(f)))
            .unwrap_or_else(|| "no recording".into());
        html.push_str(&format!(
            "<div class=\"case\" id=\"i{idx}\"><img src=\"{thumb}\" alt=\"instance {idx}\"><br>\
             <b>#{idx}</b> {rel} <span class=\"kind\" style=\"background:rgb({r},{g},{b})\">{kind}</span><br>\
             {instr}<br>margin {margin}, penetration {pen}<br><small>{detail}</small><br>{link}</div>\n",
            idx = c.index,
            rel = c.relation,
            kind = c.kind,
            instr = html_escape(&c.instruction),
            detail = html_escape(&c.detail),
        ));
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            c.index,
            c.relation,
            c.kind,
            c.margin_m
                .map(|m| format!("{:+.1}", m * 1e3))
                .unwrap_or_else(|| "—".into()),
            c.instruction.replace('|', "\\|"),
            c.recording.clone().unwrap_or_default()
        ));
    }
    html.push_str("</body></html>\n");
    crate::util::write_atomic(&dir.join("index.html"), html.as_bytes())?;
    crate::util::write_atomic(&dir.join("summary.md"), md.as_bytes())?;
    Ok(())
}
