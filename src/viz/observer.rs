//! The recording as the observer of a run: what each stage of the pipeline, the sampler and the
//! settle logs, and where (the entity paths of the module docs).

use super::*;

impl RunObserver for Recording {
    fn on_scene(&mut self, scene: &Scene) {
        self.sampler_from_object.clear();
        self.scene_poses = scene
            .objects
            .iter()
            .map(|o| (o.id, o.world_from_object))
            .collect();
        let cam = &scene.camera;
        let k = &cam.intrinsics;
        self.log_static("/camera", &transform(&cam.world_from_camera));
        self.log_static(
            "/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution(
                [k.fx, k.fy],
                [k.width as f32, k.height as f32],
            )
            .with_principal_point([k.cx, k.cy]),
        );
        let classes: Vec<(u16, String, Rgba32)> = scene
            .objects
            .iter()
            .map(|o| (o.id, o.display_name(), rgba(o.color_rgb)))
            .collect();
        self.log_static(
            "/",
            &rerun::AnnotationContext::new(
                classes.iter().map(|(id, name, c)| (*id, name.as_str(), *c)),
            ),
        );
        if let Some(img) = &scene.images {
            let size = [img.width, img.height];
            self.log_static(
                "/camera/image/rgb",
                &rerun::Image::from_rgb24(img.color_rgb.clone(), size),
            );
            let depth: Vec<u8> = img.depth_m.iter().flat_map(|d| d.to_le_bytes()).collect();
            self.log_static(
                "/camera/image/depth",
                &rerun::DepthImage::from_data_type_and_bytes(
                    depth,
                    size,
                    rerun::ChannelDatatype::F32,
                )
                .with_meter(1.0),
            );
            if let Some(mask) = &img.instance_mask {
                let bytes: Vec<u8> = mask.iter().flat_map(|d| d.to_le_bytes()).collect();
                self.log_static(
                    "/camera/image/mask",
                    &rerun::SegmentationImage::new(
                        bytes,
                        rerun::components::ImageFormat::segmentation(
                            size,
                            rerun::ChannelDatatype::U16,
                        ),
                    )
                    .with_opacity(1.0),
                );
            }
        }
        let [sx, sy] = scene.table.size_m;
        let t = crate::scene::TABLE_THICKNESS_M;
        self.log_static(
            "/world/table",
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[0.0, 0.0, -t / 2.0]],
                [[sx / 2.0, sy / 2.0, t / 2.0]],
            )
            .with_colors([rgba(scene.table.color_rgb)])
            .with_fill_mode(rerun::FillMode::Solid),
        );
        for o in &scene.objects {
            let path = format!("/world/objects/{}/mesh", o.id);
            self.log_static(&path, &transform(&o.world_from_object));
            self.log_static(&path, &mesh3d(&o.mesh, o.color_rgb));
            self.meshes.insert(o.id, o.mesh.clone());
            // The judge's idea of the object: its own entity, to toggle against the mesh.
            if let Ok(collision) = crate::physics::collision_mesh(o.id, &o.shape) {
                let path = format!("/world/objects/{}/collision", o.id);
                self.log_static(&path, &transform(&o.world_from_object));
                self.log_static(&path, &collision_mesh3d(&collision));
                self.collision_meshes.insert(o.id, collision);
            }
        }
    }

    fn on_grounded(&mut self, scene: &Scene, command: &str, g: &GroundedCommand) {
        let name = |id: u16| {
            scene
                .object(id)
                .map(|o| o.display_name())
                .unwrap_or_default()
        };
        let mut md = format!(
            "# Parse\n\n**command:** {command}\n\n| part | phrase | grounded to |\n|---|---|---|\n| movable | {} | {} |\n",
            g.parsed.movable,
            name(g.movable_id)
        );
        for (phrase, id) in g.parsed.references.iter().zip(&g.reference_ids) {
            md.push_str(&format!("| reference | {phrase} | {} |\n", name(*id)));
        }
        md.push_str(&format!(
            "\n**relation:** `{}` ({})\n\n**confidence:** {:.2} (the reading's score less the best rival meaning's; below {:.2} or with a rival within {:.2} the run stops and asks)\n\n## Readings considered\n\n{}\n\n## Scene objects\n\n",
            g.parsed.relation.as_str(),
            g.parsed.relation.phrase(),
            g.confidence,
            crate::language::CONFIDENT_SCORE,
            crate::language::COMPETITOR_GAP,
            g.readings
                .iter()
                .map(|r| format!("- {r}"))
                .collect::<Vec<_>>()
                .join("\n")
        ));
        for o in &scene.objects {
            self.roles.insert(o.id, Role::of(o.id, g));
            md.push_str(&format!(
                "- {} — {}\n",
                o.display_name(),
                Role::of(o.id, g).as_str()
            ));
        }
        self.log_static("/parse", &rerun::TextDocument::from_markdown(md.clone()));
        self.parse_md = md;
        // A goal stored with this instruction (a dataset's ground truth), for comparison.
        let known_goal = scene
            .instructions
            .iter()
            .find(|i| i.text == command)
            .and_then(|i| i.goal.as_ref());
        if let (Some(goal), Some(o)) = (
            known_goal.and_then(|g| crate::geometry::pose_from_xyzw(g).ok()),
            scene.object(g.movable_id),
        ) {
            self.log_static("/world/ground_truth/goal", &transform(&goal));
            self.log_static(
                "/world/ground_truth/goal/mesh",
                &mesh3d(&o.mesh, [160, 32, 240]),
            );
        }
    }

    fn on_observed_scene(&mut self, observed: &Scene) {
        // What the sampler believed each object to be: the hull of its cloud, translucent over
        // the true mesh, so a collision behind a neighbour's unseen back is visible at once.
        for o in &observed.objects {
            if let Some(true_pose) = self.scene_poses.get(&o.id).copied() {
                self.sampler_from_object
                    .insert(o.id, o.world_from_object.inverse() * true_pose);
                // Denoising poses are of the observed frame: the cloud rides in that frame.
                self.scene_poses.insert(o.id, o.world_from_object);
            }
            let path = format!("/world/objects/{}/observed", o.id);
            self.log_static(&path, &transform(&o.world_from_object));
            let [r, g, b] = o.color_rgb;
            self.log_static(
                &path,
                &mesh3d(&o.mesh, [r, g, b])
                    .with_albedo_factor(Rgba32::from_unmultiplied_rgba(r, g, b, 90)),
            );
        }
    }

    fn on_clouds(&mut self, clouds: &[ObjectCloud]) {
        for ObjectCloud {
            id,
            role,
            points: pts,
        } in clouds
        {
            self.log_static(
                &format!("/world/objects/{id}/cloud"),
                &rerun::Points3D::new(pts.iter().map(|p| p.to_array()))
                    .with_colors([rgba(role_rgb(*role))])
                    .with_radii([0.002]),
            );
            if *role == Role::Movable {
                self.movable_cloud = Some(pts.clone());
            }
        }
    }

    fn on_report(&mut self, scene: &Scene, report: &RunReport) {
        let _ = self.rec.reset_time();
        let movable_id = report.grounded.movable_id;
        // Where the samples went: the model's mode against its spread.
        if self.candidates.len() >= 2 {
            let img = crate::viz::report::density_image(
                scene,
                movable_id,
                &self.region_outline,
                &self.candidates,
                360,
                0.02,
            );
            let flat: Vec<u8> = img.pixels.iter().flatten().copied().collect();
            self.log_static(
                "/density",
                &rerun::Image::from_rgb24(flat, [img.width as u32, img.height as u32]),
            );
        }
        let goal = report.goal_pose;
        self.log_static("/world/sampler/pose", &transform(&goal));
        if let Some(o) = scene.object(movable_id) {
            self.log_static("/world/sampler/pose/mesh", &mesh3d(&o.mesh, MOVABLE_RGB));
            if let Some(pts) = &self.movable_cloud {
                // Cloud points are in the world at the object's scene pose; carry them to the goal.
                let object_from_world = o.world_from_object.inverse();
                let moved = pts
                    .iter()
                    .map(|p| object_from_world.transform_point(*p).to_array());
                self.log_static(
                    "/world/sampler/pose/cloud",
                    &rerun::Points3D::new(moved)
                        .with_colors([rgba(MOVABLE_RGB)])
                        .with_radii([0.002]),
                );
            }
        }
        self.log_static(
            "/world/sampler/candidates",
            &rerun::Points3D::new(self.candidates.iter().map(|c| c.0))
                .with_colors(self.candidates.iter().map(|c| rgba(candidate_rgb(c.1))))
                .with_radii([0.004]),
        );
        let yes = |b: bool| if b { "✅ yes" } else { "❌ no" };
        let mut md = format!(
            "# Verdict\n\n| | |\n|---|---|\n| pose accuracy | {} |\n| physical realism | {} |\n| **overall success** | **{}** |\n\n## Relation `{}`\n\nmargin at the goal pose: {:+.1} mm; after settling: {:+.1} mm\n\n| constraint | slack (mm) |\n|---|---|\n",
            yes(report.pose_accurate()),
            yes(report.realism.realistic),
            yes(report.success()),
            report.verdict.relation.as_str(),
            report.verdict.margin_m * 1e3,
            report.settled_verdict.margin_m * 1e3,
        );
        for c in &report.verdict.constraints {
            md.push_str(&format!("| {} | {:+.1} |\n", c.name, c.slack_m * 1e3));
        }
        let r = &report.realism;
        md.push_str(&format!(
            "\n## Physics\n\n| check | value |\n|---|---|\n| initial penetration | {:.1} mm |\n| at rest | {} after {:.2} s ({} steps) |\n| movable drift | {:.1} mm, {:.1}° |\n| largest other displacement | {:.1} mm |\n",
            r.initial_penetration_m * 1e3,
            yes(r.settle.at_rest),
            r.settle.duration_secs,
            r.settle.steps,
            r.movable_drift_m * 1e3,
            r.movable_turn_rad.to_degrees(),
            r.max_other_displacement_m * 1e3,
        ));
        for f in r.failures() {
            md.push_str(&format!("\n- {f}"));
        }
        md.push_str(&format!(
            "\n\n{} candidate(s) tried by the sampler{}.\n",
            report.candidates_tried,
            match report.nudge_m {
                Some(m) if report.moved_for_room => format!(
                    "; the goal is a pass moved {:.0} mm on the table to leave the seen neighbours more room",
                    m * 1e3
                ),
                Some(m) => format!(
                    "; every sample was blocked, the goal is one moved {:.0} mm sideways",
                    m * 1e3
                ),
                None => String::new(),
            }
        ));
        self.log_static("/verdict", &rerun::TextDocument::from_markdown(md));
    }

    fn on_error(&mut self, error: &RunError) {
        let _ = self.rec.reset_time();
        if let RunError::Language(crate::language::LanguageError::Uncertain { command, readings }) =
            error
        {
            self.log_static(
                "/parse",
                &rerun::TextDocument::from_markdown(format!(
                    "# Parse: uncertain\n\n**command:** {command}\n\nThe command can be read more than one way, and no reading is clearly best, so nothing was placed. Readings:\n\n{readings}\n\nSay which (e.g. \"to the left of\" instead of \"next to\").\n"
                )),
            );
        }
        self.log_static(
            "/verdict",
            &rerun::TextDocument::from_markdown(format!("# Run failed\n\n{error}\n")),
        );
    }
}

impl SamplerObserver for Recording {
    fn on_region(&mut self, region: &Region) {
        self.region_outline = region.outline();
        self.log_static(
            "/world/region",
            &rerun::LineStrips3D::new([region
                .outline()
                .iter()
                .map(|p| p.to_array())
                .collect::<Vec<_>>()])
            .with_colors([rgba([255, 215, 0])])
            .with_radii([0.002]),
        );
    }

    fn on_sampler_settings(&mut self, s: &crate::sampler::SamplerSettings) {
        let steps = if s.steps == s.trained_steps {
            format!("{} steps of DDPM (the paper's Algorithm 1)", s.steps)
        } else {
            format!(
                "{} {} steps (the model was trained with {})",
                s.steps, s.solver, s.trained_steps
            )
        };
        let height = match s.planar_height {
            "table" => "relations other than \"on top of\" decode the height over the table",
            _ => "the height is decoded over the seen surfaces (the model's own rule)",
        };
        let room = if s.prefer_room_m > 0.0 {
            format!(
                ", the pass with the most room to the neighbours (up to {:.0} mm)",
                s.prefer_room_m * 1e3
            )
        } else {
            String::new()
        };
        let nudge = if s.nudge_m > 0.0 {
            format!(
                "; when every candidate is blocked, the least penetrating moved sideways by up to {:.0} mm",
                s.nudge_m * 1e3
            )
        } else {
            String::new()
        };
        // Seeking room needs the room preference (the selection measures room only then).
        let seek = if s.seek_room_m > 0.0 && s.prefer_room_m > 0.0 {
            format!(
                "; a chosen pass leaving under {:.0} mm of room moved on the table by up to {:.0} mm to leave more",
                s.seek_room_m.min(s.prefer_room_m) * 1e3,
                crate::sampler::diffusion::SEEK_MAX_M * 1e3
            )
        } else {
            String::new()
        };
        self.sampler_md = format!(
            "\n## How it sampled\n\n- model: `{}` (training step {})\n- {steps}\n- physics guidance {}, {:.0} mm clear of the other objects\n- {} sample(s), selection `{}`{room}{nudge}{seek}\n- {height}\n- text: `{}`, seed {}\n",
            s.model_dir,
            s.train_step,
            s.guidance,
            s.object_clearance_m * 1e3,
            s.samples,
            s.select,
            s.text,
            s.seed
        );
    }

    fn on_model_text(&mut self, text: &str) {
        let md = format!(
            "{}\n## What the model reads\n\n{text}\n{}",
            self.parse_md, self.sampler_md
        );
        self.log_static("/parse", &rerun::TextDocument::from_markdown(md));
    }

    fn on_denoise_step(&mut self, step: &DenoiseStep) {
        let _ = self.rec.reset_time();
        if step.index == 0 {
            self.start_denoise_samples(step.world_from_object.len());
        }
        self.rec
            .set_time_sequence(DENOISE_TIMELINE, step.index as i64);
        for (k, pose) in step.world_from_object.iter().enumerate() {
            if let Some(pose) = pose {
                self.log_denoise_sample(step, k, pose);
            }
        }
    }

    fn on_candidate(&mut self, c: &Candidate) {
        self.mark_x0_entries();
        self.rec
            .set_time_sequence(CANDIDATE_TIMELINE, c.index as i64);
        let movable = self
            .roles
            .iter()
            .find(|(_, r)| **r == Role::Movable)
            .map(|(id, _)| *id);
        let offset = movable
            .and_then(|id| self.sampler_from_object.get(&id))
            .copied()
            .unwrap_or(Pose3::IDENTITY);
        // Where the real object would go (the sampler's pose is of its observed frame).
        let drawn = c.world_from_object * offset;
        let t = drawn.translation;
        self.candidates.push(([t.x, t.y, t.z], c.accepted));
        self.log("/world/sampler/candidate", &transform(&drawn));
        if let Some(mesh) = movable.and_then(|id| self.meshes.get(&id)) {
            self.log(
                "/world/sampler/candidate/mesh",
                &mesh3d(mesh, candidate_rgb(c.accepted)),
            );
        }
        self.log(
            "/plots/candidates/margin_m",
            &rerun::Scalars::single(c.verdict.margin_m as f64),
        );
        self.log(
            "/plots/candidates/penetration_m",
            &rerun::Scalars::single(c.penetration_m as f64),
        );
        self.log(
            "/plots/candidates/hidden_points",
            &rerun::Scalars::single(c.hidden_points as f64),
        );
        if let Some((_, moved_m)) = c.nudged_from {
            self.log(
                "/plots/candidates/nudge_m",
                &rerun::Scalars::single(moved_m as f64),
            );
        }
        if let Some(score) = c.score {
            self.log(
                "/plots/candidates/score",
                &rerun::Scalars::single(score as f64),
            );
        }
    }
}

impl SettleObserver for Recording {
    fn on_step(&mut self, step: usize, sim_time_secs: f32, states: &[BodyState]) {
        let _ = self.rec.reset_time();
        if step == 0 {
            self.start_poses.clear();
            for s in states {
                self.start_poses.insert(s.id, s.pose);
                let color = self
                    .roles
                    .get(&s.id)
                    .copied()
                    .map(role_rgb)
                    .unwrap_or(IRRELEVANT_RGB);
                if let Some(mesh) = self.meshes.get(&s.id) {
                    self.log_static(
                        &format!("/physics/objects/{}/mesh", s.id),
                        &mesh3d(mesh, color),
                    );
                }
                if let Some(mesh) = self.collision_meshes.get(&s.id) {
                    self.log_static(
                        &format!("/physics/objects/{}/collision", s.id),
                        &collision_mesh3d(mesh),
                    );
                }
            }
        }
        self.rec
            .set_duration_secs(SIM_TIMELINE, sim_time_secs as f64);
        for s in states {
            self.log(&format!("/physics/objects/{}", s.id), &transform(&s.pose));
            self.log(
                &format!("/physics/plots/linear_speed_mps/{}", s.id),
                &rerun::Scalars::single(s.linvel_mps.length() as f64),
            );
            self.log(
                &format!("/physics/plots/angular_speed_radps/{}", s.id),
                &rerun::Scalars::single(s.angvel_radps.length() as f64),
            );
            let moved = self
                .start_poses
                .get(&s.id)
                .map(|p0| (s.pose.translation - p0.translation).length())
                .unwrap_or(0.0);
            self.log(
                &format!("/physics/plots/displacement_m/{}", s.id),
                &rerun::Scalars::single(moved as f64),
            );
        }
    }
}
