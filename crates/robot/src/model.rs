use nalgebra::{Isometry3, Matrix3, Point3, Unit, Vector3};

/// Motion range of a joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Revolute joint with position limits (rad).
    Revolute {
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
    },
    /// Unlimited revolute joint.
    Continuous,
}

/// One actuated joint of the chain; joint `i` moves link `i + 1` (link 0 is the fixed base).
#[derive(Clone, Debug)]
pub struct JointModel {
    /// URDF joint name.
    pub name: String,
    /// Pose of the joint frame in the parent link frame at q = 0 (URDF `origin`); the child link
    /// frame is the joint frame rotated about `axis` by q.
    pub parent_from_joint: Isometry3<f64>,
    /// Rotation axis in the joint (= child link) frame.
    pub axis: Unit<Vector3<f64>>,
    /// Position limits.
    pub kind: JointKind,
    /// Effort limit (N·m), URDF `limit/effort`.
    pub effort_limit: f64,
    /// Velocity limit (rad/s), URDF `limit/velocity`.
    pub velocity_limit: f64,
    /// Viscous damping (N·m·s/rad), URDF `dynamics/damping` (0 when absent).
    pub damping: f64,
    /// Dry friction (N·m), URDF `dynamics/friction` (0 when absent).
    pub friction: f64,
}

/// Inertial data of a link, as in the URDF: mass, centre of mass and inertia about it, link frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkInertial {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the link frame (m).
    pub com: Point3<f64>,
    /// Inertia tensor about the centre of mass, in link-frame axes (kg·m²).
    pub inertia_com: Matrix3<f64>,
}

/// A collision primitive in its link frame (used for occlusion rays, not contact).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CollisionShape {
    /// Capsule between two points.
    Capsule {
        /// First end (link frame).
        a: Point3<f64>,
        /// Second end (link frame).
        b: Point3<f64>,
        /// Radius (m).
        radius: f64,
    },
    /// Box with half extents, posed in the link frame.
    Cuboid {
        /// Pose of the box centre in the link frame.
        link_from_shape: Isometry3<f64>,
        /// Half extents (m).
        half_extents: Vector3<f64>,
    },
    /// Cylinder along its local z axis.
    Cylinder {
        /// Pose of the cylinder centre in the link frame.
        link_from_shape: Isometry3<f64>,
        /// Half of the length along local z (m).
        half_height: f64,
        /// Radius (m).
        radius: f64,
    },
    /// Sphere.
    Ball {
        /// Centre in the link frame.
        center: Point3<f64>,
        /// Radius (m).
        radius: f64,
    },
}

/// A `<visual>` mesh of a link: for the viewer only, never for the dynamics or the camera's
/// occlusion (those use [`LinkModel::collision`]).
#[derive(Clone, Debug, PartialEq)]
pub struct VisualMesh {
    /// The file as the URDF names it (`package://PKG/…`, `file://…`, or a path relative to the
    /// URDF's folder).
    pub filename: String,
    /// Pose of the mesh's frame in the link frame.
    pub link_from_mesh: Isometry3<f64>,
    /// Scale of the mesh per axis (1 where the URDF gives none).
    pub scale: Vector3<f64>,
    /// Colour of its material (RGBA in [0, 1]), where the URDF gives one.
    pub rgba: Option<[f64; 4]>,
}

/// One rigid link.
#[derive(Clone, Debug)]
pub struct LinkModel {
    /// URDF link name.
    pub name: String,
    /// Inertial data (the fixed base's is kept for completeness).
    pub inertial: LinkInertial,
    /// Collision primitives in the link frame.
    pub collision: Vec<CollisionShape>,
    /// Visual meshes in the link frame (those of links merged into it included).
    pub visual: Vec<VisualMesh>,
}

/// An immutable serial-chain robot: `links[0]` is the fixed base, joint `i` connects `links[i]` to
/// `links[i + 1]`, and the tool (end-effector) frame is fixed on the last link.
///
/// Fixed joints inside the chain are merged into the link before them (inertials combined), so the
/// chain holds only the moving joints.
#[derive(Clone, Debug)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// Links, base first.
    pub links: Vec<LinkModel>,
    /// Moving joints, base to tip.
    pub joints: Vec<JointModel>,
    /// Name of the tool frame (the URDF's last fixed child link, or the last link).
    pub tool_name: String,
    /// Pose of the tool frame in the last link's frame.
    pub last_link_from_tool: Isometry3<f64>,
    /// Gravity in the base frame (m/s²).
    pub gravity: Vector3<f64>,
    /// Collision meshes skipped at load (link names): only primitives become ray targets.
    pub skipped_collision_meshes: Vec<String>,
}

impl RobotModel {
    /// Number of degrees of freedom.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Effort limits (N·m), one per joint.
    pub fn effort_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.effort_limit).collect()
    }

    /// Velocity limits (rad/s), one per joint.
    pub fn velocity_limits(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.velocity_limit).collect()
    }

    /// A copy of this model with `mass` (kg) added at `com_in_tool` (tool frame) to the last link,
    /// as a point mass; how a payload or a board carried by the end-effector changes the plant.
    pub fn with_tool_payload(
        &self,
        mass: f64,
        com_in_tool: Point3<f64>,
        inertia_com: Matrix3<f64>,
    ) -> Self {
        let mut out = self.clone();
        if let Some(last) = out.links.last_mut() {
            let c = self.last_link_from_tool.transform_point(&com_in_tool);
            let r = self.last_link_from_tool.rotation.to_rotation_matrix();
            let added = LinkInertial {
                mass,
                com: c,
                inertia_com: r.matrix() * inertia_com * r.matrix().transpose(),
            };
            last.inertial = combine_inertials(&last.inertial, &added);
        }
        out
    }

    /// A copy of this model with each moving link's mass and inertia tensor multiplied by
    /// `scales[i]` (link i + 1, base to tip; centres of mass unchanged): an arm whose links
    /// weigh other than its URDF says. Errors when the length is not the number of joints.
    pub fn with_link_mass_scales(&self, scales: &[f64]) -> Result<Self, crate::RobotModelError> {
        self.check_len("link mass scales", scales.len())?;
        let mut out = self.clone();
        for (link, s) in out.links.iter_mut().skip(1).zip(scales) {
            link.inertial.mass *= s;
            link.inertial.inertia_com *= *s;
        }
        Ok(out)
    }

    pub(crate) fn check_len(
        &self,
        what: &'static str,
        got: usize,
    ) -> Result<(), crate::RobotModelError> {
        if got == self.dof() {
            Ok(())
        } else {
            Err(crate::RobotModelError::DofMismatch {
                what,
                expected: self.dof(),
                got,
            })
        }
    }
}

/// Inertia of a body about a point offset by `d` from its centre of mass (parallel-axis theorem).
pub(crate) fn shift_inertia(
    inertia_com: &Matrix3<f64>,
    mass: f64,
    d: &Vector3<f64>,
) -> Matrix3<f64> {
    inertia_com + mass * (Matrix3::identity() * d.dot(d) - d * d.transpose())
}

/// Two rigid inertials expressed in the same frame, combined into one.
pub(crate) fn combine_inertials(a: &LinkInertial, b: &LinkInertial) -> LinkInertial {
    let mass = a.mass + b.mass;
    if mass <= 0.0 {
        return *a;
    }
    let com = Point3::from((a.com.coords * a.mass + b.com.coords * b.mass) / mass);
    let inertia_com = shift_inertia(&a.inertia_com, a.mass, &(a.com - com))
        + shift_inertia(&b.inertia_com, b.mass, &(b.com - com));
    LinkInertial {
        mass,
        com,
        inertia_com,
    }
}
