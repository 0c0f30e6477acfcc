//! Occlusion: rays from the camera centre to each feature against the robot's link primitives,
//! the board's box and static obstacles (parry3d-f64).

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::SharedShape;
use vs_robot::{CameraMounting, CollisionShape};

use crate::{Projection, Rig, VisionError};

/// Default distance (m) before a feature at which its ray stops, [`OcclusionScene::ray_end_margin`].
pub const DEFAULT_RAY_END_MARGIN: f64 = 5e-4;

/// A static box in the world (a table, a post, a wall).
#[derive(Clone, Debug, PartialEq)]
pub struct BoxObstacle {
    /// Label.
    pub name: String,
    /// Pose of the box centre in the base frame.
    pub base_from_box: Isometry3<f64>,
    /// Half extents (m).
    pub half_extents: Vector3<f64>,
}

/// What blocks a ray.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Occluder {
    /// Link `index` of the robot model (0 = base).
    Link(usize),
    /// The board's own box (e.g. seen from behind).
    Board,
    /// Static obstacle `index`.
    Obstacle(usize),
}

/// Why a feature is or is not seen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VisibilityStatus {
    /// In front, inside the image, unobstructed.
    Visible,
    /// Depth ≤ [`crate::NEAR_PLANE`].
    BehindCamera,
    /// In front, but the pixel is outside the image.
    OutsideImage,
    /// The segment from the camera centre hits this collider first.
    Occluded(Occluder),
}

/// One feature's projection and visibility.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Visibility {
    /// The ideal projection (20).
    pub projection: Projection,
    /// Why it is (not) seen.
    pub status: VisibilityStatus,
    /// `status == Visible`.
    pub visible: bool,
}

#[derive(Clone)]
struct Collider {
    who: Occluder,
    /// Pose of the shape in its carrier's frame (link frame, board frame or base frame).
    carrier_from_shape: Isometry3<f64>,
    shape: SharedShape,
}

/// The robot's link primitives (moving with the links), the board box (moving with the board)
/// and static boxes, for line-of-sight tests; owns the [`Rig`] it was built for.
///
/// A feature is visible iff it is in front of the camera, its pixel is inside the image, and the
/// segment from the camera centre to the feature, shortened by [`Self::ray_end_margin`]
/// (0.5 mm by default) at the feature's end, hits no collider. The margin is what keeps a
/// feature printed on the board's front face from being hidden by its own board; from behind,
/// the ray crosses the board's full thickness (5 mm) before the feature and is blocked.
///
/// The camera centre inside a collider: the camera is a physical object outside every body, so
/// a collider that contains the camera centre (the capsule around the hand an eye-in-hand
/// camera is bolted to, if the primitives are coarse) is a modelling artefact; it is skipped
/// for that camera position, and reported by [`Self::colliders_containing_camera`]. Every
/// other collider is tested with a solid ray starting exactly at the camera centre.
#[derive(Clone)]
pub struct OcclusionScene {
    rig: Rig,
    links: Vec<Collider>,
    link_of: Vec<usize>,
    board: Collider,
    obstacles: Vec<Collider>,
    obstacle_names: Vec<String>,
    ray_end_margin: f64,
}

/// nalgebra isometry → parry (glam) pose.
pub fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x, t.y, t.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn to_vec(p: &Point3<f64>) -> Vector {
    Vector::new(p.x, p.y, p.z)
}

fn collider_of(shape: &CollisionShape, who: Occluder) -> Collider {
    match *shape {
        CollisionShape::Capsule { a, b, radius } => Collider {
            who,
            carrier_from_shape: Isometry3::identity(),
            shape: SharedShape::capsule(to_vec(&a), to_vec(&b), radius),
        },
        CollisionShape::Cuboid {
            link_from_shape,
            half_extents,
        } => Collider {
            who,
            carrier_from_shape: link_from_shape,
            shape: SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
        },
        // parry's cylinder is along its local y; the model's along local z: rotate y onto z.
        CollisionShape::Cylinder {
            link_from_shape,
            half_height,
            radius,
        } => Collider {
            who,
            carrier_from_shape: link_from_shape
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            shape: SharedShape::cylinder(half_height, radius),
        },
        CollisionShape::Ball { center, radius } => Collider {
            who,
            carrier_from_shape: Isometry3::translation(center.x, center.y, center.z),
            shape: SharedShape::ball(radius),
        },
    }
}

impl OcclusionScene {
    /// Builds the scene for `rig` (its robot's collision primitives and its board's box) and the
    /// static `obstacles`.
    pub fn new(rig: Rig, obstacles: Vec<BoxObstacle>) -> Self {
        let mut links = Vec::new();
        let mut link_of = Vec::new();
        for (i, link) in rig.robot().links.iter().enumerate() {
            for s in &link.collision {
                links.push(collider_of(s, Occluder::Link(i)));
                link_of.push(i);
            }
        }
        let body = &rig.board().body;
        let he = body.half_extents();
        let board = Collider {
            who: Occluder::Board,
            carrier_from_shape: body.board_from_box(),
            shape: SharedShape::cuboid(he.x, he.y, he.z),
        };
        let obstacle_names = obstacles.iter().map(|o| o.name.clone()).collect();
        let obstacles = obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| Collider {
                who: Occluder::Obstacle(i),
                carrier_from_shape: o.base_from_box,
                shape: SharedShape::cuboid(o.half_extents.x, o.half_extents.y, o.half_extents.z),
            })
            .collect();
        Self {
            rig,
            links,
            link_of,
            board,
            obstacles,
            obstacle_names,
            ray_end_margin: DEFAULT_RAY_END_MARGIN,
        }
    }

    /// The same scene with another ray end margin (m, finite and ≥ 0).
    #[must_use]
    pub fn with_ray_end_margin(mut self, margin: f64) -> Self {
        self.ray_end_margin = if margin.is_finite() {
            margin.max(0.0)
        } else {
            DEFAULT_RAY_END_MARGIN
        };
        self
    }

    /// Distance (m) before the feature at which each ray stops.
    pub fn ray_end_margin(&self) -> f64 {
        self.ray_end_margin
    }

    /// The rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Name of an occluder, for messages.
    pub fn occluder_name(&self, who: Occluder) -> String {
        match who {
            Occluder::Link(i) => self
                .rig
                .robot()
                .links
                .get(i)
                .map_or_else(|| format!("link {i}"), |l| l.name.clone()),
            Occluder::Board => format!("board `{}`", self.rig.board().name),
            Occluder::Obstacle(i) => self
                .obstacle_names
                .get(i)
                .map_or_else(|| format!("obstacle {i}"), |n| format!("obstacle `{n}`")),
        }
    }

    /// Every collider posed in the base frame at q.
    fn posed(&self, q: &[f64]) -> Result<Vec<(Occluder, Pose, &SharedShape)>, VisionError> {
        let link_poses = self.rig.robot().link_poses(q)?;
        let base_from_board = self.rig.base_from_board(q)?;
        let mut out = Vec::with_capacity(self.links.len() + 1 + self.obstacles.len());
        for (c, &i) in self.links.iter().zip(&self.link_of) {
            out.push((
                c.who,
                to_pose(&(link_poses[i] * c.carrier_from_shape)),
                &c.shape,
            ));
        }
        out.push((
            Occluder::Board,
            to_pose(&(base_from_board * self.board.carrier_from_shape)),
            &self.board.shape,
        ));
        for c in &self.obstacles {
            out.push((c.who, to_pose(&c.carrier_from_shape), &c.shape));
        }
        Ok(out)
    }

    /// Colliders that contain the camera centre at q (skipped by the rays, see the type's docs).
    pub fn colliders_containing_camera(&self, q: &[f64]) -> Result<Vec<Occluder>, VisionError> {
        let c = self.rig.base_from_camera(q)?.translation.vector;
        let c = Vector::new(c.x, c.y, c.z);
        Ok(self
            .posed(q)?
            .into_iter()
            .filter(|(_, pose, shape)| shape.contains_point(pose, c))
            .map(|(who, _, _)| who)
            .collect())
    }

    /// Visibility of every feature at q, in the board's feature order.
    pub fn visibility(&self, q: &[f64]) -> Result<Vec<Visibility>, VisionError> {
        let projections = self.rig.project(q)?;
        let camera = self.rig.base_from_camera(q)?.translation.vector;
        let c = Vector::new(camera.x, camera.y, camera.z);
        let features = self.rig.features_in_base(q)?;
        let colliders: Vec<_> = self
            .posed(q)?
            .into_iter()
            .filter(|(_, pose, shape)| !shape.contains_point(pose, c))
            .collect();
        Ok(projections
            .into_iter()
            .zip(features)
            .map(|(projection, f)| {
                let status = if !projection.in_front {
                    VisibilityStatus::BehindCamera
                } else if !projection.in_image {
                    VisibilityStatus::OutsideImage
                } else {
                    let d = Vector::new(f.x, f.y, f.z) - c;
                    let len = d.length();
                    let max_toi = len - self.ray_end_margin;
                    if max_toi <= 0.0 {
                        VisibilityStatus::Visible
                    } else {
                        let ray = Ray::new(c, d / len);
                        colliders
                            .iter()
                            .filter_map(|(who, pose, shape)| {
                                shape.cast_ray(pose, &ray, max_toi, true).map(|t| (t, *who))
                            })
                            .min_by(|a, b| a.0.total_cmp(&b.0))
                            .map_or(VisibilityStatus::Visible, |(_, who)| {
                                VisibilityStatus::Occluded(who)
                            })
                    }
                };
                Visibility {
                    projection,
                    status,
                    visible: status == VisibilityStatus::Visible,
                }
            })
            .collect())
    }

    /// Pairs (robot link, board or obstacle) whose bodies intersect at q: a configuration check
    /// (the arm through the board or the table), not part of visibility. In eye-to-hand the board
    /// rides on the last link, so that pair is not reported.
    pub fn penetrations(&self, q: &[f64]) -> Result<Vec<(Occluder, Occluder)>, VisionError> {
        let posed = self.posed(q)?;
        let last = self.rig.robot().links.len() - 1;
        let carried = self.rig.mounting().kind == CameraMounting::EyeToHand;
        let mut out = Vec::new();
        for (who_a, pose_a, shape_a) in posed
            .iter()
            .filter(|(w, _, _)| matches!(w, Occluder::Link(_)))
        {
            for (who_b, pose_b, shape_b) in posed
                .iter()
                .filter(|(w, _, _)| !matches!(w, Occluder::Link(_)))
            {
                if carried && *who_b == Occluder::Board && *who_a == Occluder::Link(last) {
                    continue;
                }
                let hit = parry3d_f64::query::intersection_test(
                    pose_a,
                    shape_a.as_ref(),
                    pose_b,
                    shape_b.as_ref(),
                )
                .map(|r| r.intersecting)
                .unwrap_or(false);
                if hit && !out.contains(&(*who_a, *who_b)) {
                    out.push((*who_a, *who_b));
                }
            }
        }
        Ok(out)
    }
}
