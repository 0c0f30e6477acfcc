//! Logging the static scene: view coordinates, robot links, board, obstacles, camera.

#[allow(clippy::wildcard_imports)]
use super::*;

impl Inner {
    pub(super) fn log_static(&mut self, scene: &StaticScene) -> Result<(), RecorderError> {
        self.log_static_at(WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP())?;

        // Links: unique, valid path parts from the link names.
        self.link_paths.clear();
        for (i, link) in scene.link_shapes.iter().enumerate() {
            let mut part = if link.name.is_empty() {
                format!("link{i}")
            } else {
                sanitize(&link.name)
            };
            let candidate = |p: &str| format!("{ROBOT}/{p}");
            if self.link_paths.contains(&candidate(&part)) {
                part = format!("{part}_{i}");
            }
            self.link_paths.push(candidate(&part));
        }
        for (i, link) in scene.link_shapes.iter().enumerate() {
            self.log_link_shapes(i, &link.primitives)?;
            self.log_link_meshes(i, &link.meshes)?;
        }

        // Board.
        let board = &scene.board;
        self.feature_colors = board.features.iter().map(|(_, c)| *c).collect();
        self.log_static_at(
            BOARD_BOX,
            &Boxes3D::from_centers_and_half_sizes(
                [v3(&board.box_pose_in_board.translation.vector)],
                [v3(&board.half_extents)],
            )
            .with_quaternions([quat(&board.box_pose_in_board.rotation)])
            .with_colors([BOARD_COLOR])
            .with_fill_mode(FillMode::Solid),
        )?;
        let radius = (board.half_extents.x.min(board.half_extents.y) * 0.06).clamp(0.002, 0.01);
        self.log_static_at(
            BOARD_FEATURES,
            &Points3D::new(board.features.iter().map(|(p, _)| p3(p)))
                .with_colors(board.features.iter().map(|(_, c)| *c))
                .with_radii([radius as f32])
                .with_labels((0..board.features.len()).map(feature_label)),
        )?;

        // Camera: pinhole below the camera entity so the 2D view has its own origin.
        let cam = &scene.camera;
        self.log_static_at(
            IMAGE,
            &Pinhole::new([
                [cam.fx as f32, 0.0, 0.0],
                [0.0, cam.fy as f32, 0.0],
                [cam.u0 as f32, cam.v0 as f32, 1.0],
            ])
            .with_resolution([cam.width as f32, cam.height as f32])
            .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
            .with_image_plane_distance(IMAGE_PLANE_DISTANCE_M),
        )?;

        let (w, h) = (cam.width as f32, cam.height as f32);
        self.log_static_at(
            BORDER,
            &LineStrips2D::new([[[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]]])
                .with_colors([HIDDEN_COLOR])
                .with_radii([1.0_f32])
                .with_draw_order(5.0),
        )?;

        // Desired image paths, closed.
        let strips: Vec<Vec<[f32; 2]>> = scene
            .desired_image_paths
            .iter()
            .map(|path| {
                let mut s: Vec<[f32; 2]> = path.iter().map(p2).collect();
                if let Some(&first) = s.first() {
                    s.push(first);
                }
                s
            })
            .collect();
        let n = strips.len();
        self.log_static_at(
            DESIRED,
            &LineStrips2D::new(strips)
                .with_colors((0..n).map(|i| {
                    let [r, g, b] = self.color(i);
                    rerun::Color::from_unmultiplied_rgba(r, g, b, 140)
                }))
                .with_radii([1.0_f32])
                .with_draw_order(10.0),
        )?;

        // Obstacles.
        let obstacles = &scene.obstacles;
        self.log_static_at(
            OBSTACLES,
            &Boxes3D::from_centers_and_half_sizes(
                obstacles
                    .iter()
                    .map(|(pose, _)| v3(&pose.translation.vector)),
                obstacles.iter().map(|(_, half)| v3(half)),
            )
            .with_quaternions(obstacles.iter().map(|(pose, _)| quat(&pose.rotation)))
            .with_colors([OBSTACLE_COLOR])
            .with_fill_mode(FillMode::Solid),
        )
    }

    /// Each mesh at `LINK/meshes/k`, under a static transform from the link frame.
    fn log_link_meshes(&mut self, i: usize, meshes: &[LinkMesh]) -> Result<(), RecorderError> {
        let base = self.link_path(i).to_owned();
        for (k, m) in meshes.iter().enumerate() {
            let entity = format!("{base}/meshes/{k}");
            self.log_static_at(
                &entity,
                &Transform3D::from_translation_rotation_scale(
                    v3(&m.link_from_mesh.translation.vector),
                    quat(&m.link_from_mesh.rotation),
                    v3(&m.scale),
                ),
            )?;
            let asset = Asset3D::from_file_path(&m.path).map_err(|source| RecorderError::Io {
                action: "reading the mesh",
                path: m.path.clone(),
                source,
            })?;
            let asset = match m.rgba {
                Some(c) => asset.with_albedo_factor(rerun::Rgba32::from_unmultiplied_rgba(
                    c[0], c[1], c[2], c[3],
                )),
                None => asset,
            };
            self.log_static_at(&entity, &asset)?;
        }
        Ok(())
    }

    fn log_link_shapes(&mut self, i: usize, primitives: &[Primitive]) -> Result<(), RecorderError> {
        let color = LINK_COLORS[i % LINK_COLORS.len()];
        let base = self.link_path(i).to_owned();

        let (mut lengths, mut radii, mut starts, mut rots) = (vec![], vec![], vec![], vec![]);
        let (mut box_c, mut box_h, mut box_q) = (vec![], vec![], vec![]);
        let (mut sph_c, mut sph_r) = (vec![], vec![]);
        for prim in primitives {
            match prim {
                Primitive::Capsule { a, b, radius } => {
                    let (len, start, rot) = capsule_frame(a, b);
                    lengths.push(len);
                    radii.push(*radius as f32);
                    starts.push(start);
                    rots.push(rot);
                }
                Primitive::Box { half_extents, pose } => {
                    box_c.push(v3(&pose.translation.vector));
                    box_h.push(v3(half_extents));
                    box_q.push(quat(&pose.rotation));
                }
                Primitive::Sphere { center, radius } => {
                    sph_c.push(p3(center));
                    sph_r.push(*radius as f32);
                }
            }
        }
        if !lengths.is_empty() {
            self.log_static_at(
                &format!("{base}/capsules"),
                &Capsules3D::from_lengths_and_radii(lengths, radii)
                    .with_translations(starts)
                    .with_quaternions(rots)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        if !box_c.is_empty() {
            self.log_static_at(
                &format!("{base}/boxes"),
                &Boxes3D::from_centers_and_half_sizes(box_c, box_h)
                    .with_quaternions(box_q)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        if !sph_c.is_empty() {
            self.log_static_at(
                &format!("{base}/spheres"),
                &Ellipsoids3D::from_centers_and_radii(sph_c, sph_r)
                    .with_colors([color])
                    .with_fill_mode(FillMode::Solid),
            )?;
        }
        Ok(())
    }
}
