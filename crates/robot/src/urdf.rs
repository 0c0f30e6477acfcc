//! URDF → [`RobotModel`]: the one place where the file format meets the chain.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::RobotModelError;
use crate::capsules::{Sidecar, capsule, read_sidecar};
use crate::model::{
    CollisionShape, JointKind, JointModel, LinkInertial, LinkModel, RobotModel, VisualMesh,
    combine_inertials,
};

/// Standard gravity (m/s²) along the base frame's −z; a model field, so a user may change it.
const STANDARD_GRAVITY: f64 = 9.80665;

impl RobotModel {
    /// Loads a serial-chain robot from a URDF file, with the exact capsules of its capsule
    /// sidecar ([`RobotModel::capsule_sidecar_path`]) when there is one: each link the sidecar
    /// names gets its capsules in place of its URDF `<collision>` elements. Without a sidecar the
    /// URDF's own shapes are used.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, RobotModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| RobotModelError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let sidecar = read_sidecar(path)?;
        Self::parse(&text, &path.display().to_string(), sidecar.as_ref())
    }

    /// Loads a serial-chain robot from URDF text; `source_name` labels errors. No capsule
    /// sidecar is read: the URDF's own collision shapes are used.
    pub fn from_urdf_str(text: &str, source_name: &str) -> Result<Self, RobotModelError> {
        Self::parse(text, source_name, None)
    }

    fn parse(
        text: &str,
        source_name: &str,
        sidecar: Option<&Sidecar>,
    ) -> Result<Self, RobotModelError> {
        let depth = xml_depth(text);
        if depth > MAX_XML_DEPTH {
            return Err(RobotModelError::Parse {
                source_name: source_name.to_string(),
                reason: format!("elements nested {depth} deep (at most {MAX_XML_DEPTH})"),
            });
        }
        let robot = urdf_rs::read_from_string(text).map_err(|e| RobotModelError::Parse {
            source_name: source_name.to_string(),
            reason: e.to_string(),
        })?;
        build(&robot, source_name, sidecar)
    }
}

/// Deepest element nesting accepted. urdf-rs (over RustyXML) recurses once per level and
/// overflows a 2 MiB thread stack at a few thousand levels, which aborts the process (found by
/// tests/fuzz_loaders.rs); a URDF needs fewer than ten.
const MAX_XML_DEPTH: usize = 128;

/// Deepest nesting of start tags in XML text, by a scan that skips comments, CDATA, processing
/// instructions and declarations, and `>` inside quoted attribute values.
fn xml_depth(text: &str) -> usize {
    let b = text.as_bytes();
    let after = |from: usize, pat: &[u8]| {
        b.get(from..)
            .and_then(|r| r.windows(pat.len()).position(|w| w == pat))
            .map_or(b.len(), |p| from + p + pat.len())
    };
    let (mut depth, mut max, mut i) = (0usize, 0usize, 0usize);
    while i < b.len() {
        let rest = &b[i..];
        if b[i] != b'<' {
            i += 1;
        } else if rest.starts_with(b"<!--") {
            i = after(i + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = after(i + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = after(i + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            i = after(i + 2, b">");
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = after(i + 2, b">");
        } else {
            let mut j = i + 1;
            let mut quote = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (None, b'"' | b'\'') => quote = Some(b[j]),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if b[j - 1] != b'/' {
                depth += 1;
                max = max.max(depth);
            }
            i = j + 1;
        }
    }
    max
}

fn pose_of(origin: &urdf_rs::Pose) -> Isometry3<f64> {
    pose_from(origin.xyz.0, origin.rpy.0)
}

/// The pose of a URDF `<origin xyz rpy>`.
pub(crate) fn pose_from(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    let [x, y, z] = xyz;
    let [r, p, yaw] = rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

/// Largest magnitude accepted for any number of the file (m, rad, kg, kg·m², N·m, rad/s): far
/// beyond any manipulator, and small enough that the kinematics and the mass matrix built from
/// such numbers stay finite (a finite 1e308 overflows to inf in the first product).
pub(crate) const MAX_MAGNITUDE: f64 = 1e6;

fn finite(
    source_name: &str,
    element: &'static str,
    name: &str,
    field: &'static str,
    values: &[f64],
) -> Result<(), RobotModelError> {
    let reason = if !values.iter().all(|v| v.is_finite()) {
        format!("not a finite number: {values:?}")
    } else if values.iter().any(|v| v.abs() > MAX_MAGNITUDE) {
        format!("out of range (magnitude above {MAX_MAGNITUDE:e}): {values:?}")
    } else {
        return Ok(());
    };
    Err(RobotModelError::BadNumber {
        source_name: source_name.to_string(),
        element,
        name: name.to_string(),
        field,
        reason,
    })
}

fn link_inertial(src: &str, link: &urdf_rs::Link) -> Result<LinkInertial, RobotModelError> {
    let i = &link.inertial;
    finite(
        src,
        "link",
        &link.name,
        "inertial/origin",
        &[i.origin.xyz.0, i.origin.rpy.0].concat(),
    )?;
    let t = &i.inertia;
    finite(
        src,
        "link",
        &link.name,
        "inertial/inertia",
        &[t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz],
    )?;
    finite(src, "link", &link.name, "inertial/mass", &[i.mass.value])?;
    if i.mass.value < 0.0 {
        return Err(RobotModelError::BadInertial {
            source_name: src.to_string(),
            link: link.name.clone(),
            reason: format!("negative mass {}", i.mass.value),
        });
    }
    let local = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let pose = pose_of(&i.origin);
    let r = pose.rotation.to_rotation_matrix();
    let inertia_com = r.matrix() * local * r.matrix().transpose();
    // Physical inertia: positive semi-definite with the triangle inequality on principal moments.
    let eig = local.symmetric_eigenvalues();
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    let tol = 1e-12 * (a.abs() + b.abs() + c.abs()).max(1e-30);
    if a < -tol || b < -tol || c < -tol || a + b < c - tol || b + c < a - tol || a + c < b - tol {
        return Err(RobotModelError::BadInertial {
            source_name: src.to_string(),
            link: link.name.clone(),
            reason: format!(
                "inertia tensor is not physical (principal moments {a:.3e}, {b:.3e}, {c:.3e})"
            ),
        });
    }
    Ok(LinkInertial {
        mass: i.mass.value,
        com: Point3::from(pose.translation.vector),
        inertia_com,
    })
}

fn link_collision(
    src: &str,
    link: &urdf_rs::Link,
    sidecar: Option<&Sidecar>,
    skipped: &mut Vec<String>,
) -> Result<Vec<CollisionShape>, RobotModelError> {
    // The URDF's shapes are checked even where the sidecar replaces them: a file loads with its
    // sidecar only if it loads without.
    let mut meshes = Vec::new();
    let standard = link_shapes(src, link, &mut meshes)?;
    match sidecar.and_then(|s| s.by_link.get(&link.name)) {
        Some((_, capsules)) => Ok(capsules.clone()),
        None => {
            skipped.extend(meshes);
            Ok(standard)
        }
    }
}

/// The link's URDF `<collision>` primitives; links with meshes are pushed to `skipped`.
fn link_shapes(
    src: &str,
    link: &urdf_rs::Link,
    skipped: &mut Vec<String>,
) -> Result<Vec<CollisionShape>, RobotModelError> {
    let mut out = Vec::new();
    for c in &link.collision {
        finite(
            src,
            "link",
            &link.name,
            "collision/origin",
            &[c.origin.xyz.0, c.origin.rpy.0].concat(),
        )?;
        let pose = pose_of(&c.origin);
        let positive = |field: &'static str, v: f64| -> Result<f64, RobotModelError> {
            // Normal, not subnormal: half of a subnormal size rounds to 0 (found by fuzzing).
            if v.is_normal() && v > 0.0 && v <= MAX_MAGNITUDE {
                Ok(v)
            } else {
                Err(RobotModelError::BadNumber {
                    source_name: src.to_string(),
                    element: "link",
                    name: link.name.clone(),
                    field,
                    reason: format!(
                        "collision size must be a positive number up to {MAX_MAGNITUDE:e}, got {v}"
                    ),
                })
            }
        };
        match &c.geometry {
            // Not in the URDF specification (urdf-rs reads it); a standard file keeps capsules
            // in its sidecar instead.
            urdf_rs::Geometry::Capsule { radius, length } => {
                let radius = positive("collision/capsule/radius", *radius)?;
                let length = positive("collision/capsule/length", *length)?;
                out.push(capsule(&pose, length, radius));
            }
            urdf_rs::Geometry::Cylinder { radius, length } => out.push(CollisionShape::Cylinder {
                link_from_shape: pose,
                half_height: 0.5 * positive("collision/cylinder/length", *length)?,
                radius: positive("collision/cylinder/radius", *radius)?,
            }),
            urdf_rs::Geometry::Box { size } => {
                let [x, y, z] = size.0;
                out.push(CollisionShape::Cuboid {
                    link_from_shape: pose,
                    half_extents: Vector3::new(
                        0.5 * positive("collision/box/size", x)?,
                        0.5 * positive("collision/box/size", y)?,
                        0.5 * positive("collision/box/size", z)?,
                    ),
                });
            }
            urdf_rs::Geometry::Sphere { radius } => out.push(CollisionShape::Ball {
                center: Point3::from(pose.translation.vector),
                radius: positive("collision/sphere/radius", *radius)?,
            }),
            urdf_rs::Geometry::Mesh { .. } => skipped.push(link.name.clone()),
        }
    }
    Ok(out)
}

/// The link's `<visual>` meshes (other visual geometry is not drawn: the viewer shows the
/// collision primitives).
fn link_visual(src: &str, link: &urdf_rs::Link) -> Result<Vec<VisualMesh>, RobotModelError> {
    let bad = |field: &'static str, reason: String| RobotModelError::BadNumber {
        source_name: src.to_string(),
        element: "link",
        name: link.name.clone(),
        field,
        reason,
    };
    let mut out = Vec::new();
    for v in &link.visual {
        let urdf_rs::Geometry::Mesh { filename, scale } = &v.geometry else {
            continue;
        };
        finite(
            src,
            "link",
            &link.name,
            "visual/origin",
            &[v.origin.xyz.0, v.origin.rpy.0].concat(),
        )?;
        if filename.trim().is_empty() {
            return Err(bad("visual/mesh/filename", "empty file name".into()));
        }
        let scale = scale.map_or([1.0; 3], |s| s.0);
        if !scale
            .iter()
            .all(|s| s.is_normal() && s.abs() <= MAX_MAGNITUDE)
        {
            return Err(bad(
                "visual/mesh/scale",
                format!("scale must be finite and non-zero, got {scale:?}"),
            ));
        }
        let rgba = v
            .material
            .as_ref()
            .and_then(|m| m.color.as_ref())
            .map(|c| c.rgba.0);
        if let Some(c) = rgba.filter(|c| !c.iter().all(|x| (0.0..=1.0).contains(x))) {
            return Err(bad(
                "visual/material/color",
                format!("rgba must lie in [0, 1], got {c:?}"),
            ));
        }
        out.push(VisualMesh {
            filename: filename.clone(),
            link_from_mesh: pose_of(&v.origin),
            scale: Vector3::from(scale),
            rgba,
        });
    }
    Ok(out)
}

fn transform_shape(s: &CollisionShape, t: &Isometry3<f64>) -> CollisionShape {
    match *s {
        CollisionShape::Capsule { a, b, radius } => CollisionShape::Capsule {
            a: t.transform_point(&a),
            b: t.transform_point(&b),
            radius,
        },
        CollisionShape::Cuboid {
            link_from_shape,
            half_extents,
        } => CollisionShape::Cuboid {
            link_from_shape: t * link_from_shape,
            half_extents,
        },
        CollisionShape::Cylinder {
            link_from_shape,
            half_height,
            radius,
        } => CollisionShape::Cylinder {
            link_from_shape: t * link_from_shape,
            half_height,
            radius,
        },
        CollisionShape::Ball { center, radius } => CollisionShape::Ball {
            center: t.transform_point(&center),
            radius,
        },
    }
}

fn transform_inertial(i: &LinkInertial, t: &Isometry3<f64>) -> LinkInertial {
    let r = t.rotation.to_rotation_matrix();
    LinkInertial {
        mass: i.mass,
        com: t.transform_point(&i.com),
        inertia_com: r.matrix() * i.inertia_com * r.matrix().transpose(),
    }
}

/// The URDF's links by name, the child joint of each link and the root link, after checking
/// that the joints form one serial chain over the URDF's links (and that every link the
/// sidecar names exists).
#[allow(clippy::type_complexity)]
fn serial_chain<'r>(
    robot: &'r urdf_rs::Robot,
    src: &str,
    sidecar: Option<&Sidecar>,
) -> Result<
    (
        HashMap<&'r str, &'r urdf_rs::Link>,
        HashMap<&'r str, &'r urdf_rs::Joint>,
        &'r str,
    ),
    RobotModelError,
> {
    let not_chain = |reason: String| RobotModelError::NotSerialChain {
        source_name: src.to_string(),
        reason,
    };
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    if links.len() != robot.links.len() {
        return Err(not_chain("two links share a name".into()));
    }
    // Every link the sidecar names is one of the URDF's.
    if let Some(s) = sidecar
        && let Some((name, (i, _))) = s
            .by_link
            .iter()
            .find(|(l, _)| !links.contains_key(l.as_str()))
    {
        return Err(RobotModelError::Sidecar {
            path: s.path.clone(),
            field: format!("capsule[{i}].link"),
            reason: format!("no link `{name}` in {src}"),
        });
    }
    let mut child_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    let mut has_parent: HashMap<&str, &str> = HashMap::new();
    for j in &robot.joints {
        for l in [&j.parent.link, &j.child.link] {
            if !links.contains_key(l.as_str()) {
                return Err(not_chain(format!(
                    "joint `{}` names unknown link `{l}`",
                    j.name
                )));
            }
        }
        if let Some(prev) = has_parent.insert(j.child.link.as_str(), j.name.as_str()) {
            return Err(not_chain(format!(
                "link `{}` is the child of two joints (`{prev}`, `{}`)",
                j.child.link, j.name
            )));
        }
        if let Some(prev) = child_joint.insert(j.parent.link.as_str(), j) {
            return Err(not_chain(format!(
                "link `{}` has two child joints (`{}`, `{}`): branches are not supported",
                j.parent.link, prev.name, j.name
            )));
        }
    }
    let roots: Vec<&str> = robot
        .links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !has_parent.contains_key(l))
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(not_chain("no root link (the joints form a loop)".into())),
        many => return Err(not_chain(format!("several root links: {many:?}"))),
    };
    Ok((links, child_joint, root))
}

/// The model of a revolute or continuous joint `j` at `origin` (in the frame of the last chain
/// link), with the inertial of its child link, after checking its axis, limits and dynamics.
fn moving_joint(
    src: &str,
    j: &urdf_rs::Joint,
    origin: Isometry3<f64>,
    child: &urdf_rs::Link,
) -> Result<(JointModel, LinkInertial), RobotModelError> {
    let axis = Vector3::from(j.axis.xyz.0);
    finite(src, "joint", &j.name, "axis", axis.as_slice())?;
    let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| RobotModelError::BadNumber {
        source_name: src.to_string(),
        element: "joint",
        name: j.name.clone(),
        field: "axis",
        reason: "zero-length axis".into(),
    })?;
    let l = &j.limit;
    finite(src, "joint", &j.name, "limit", &[l.effort, l.velocity])?;
    let bad = |field: &'static str, reason: String| RobotModelError::BadNumber {
        source_name: src.to_string(),
        element: "joint",
        name: j.name.clone(),
        field,
        reason,
    };
    if l.effort <= 0.0 {
        return Err(bad(
            "limit/effort",
            format!("effort limit must be positive, got {}", l.effort),
        ));
    }
    if l.velocity <= 0.0 {
        return Err(bad(
            "limit/velocity",
            format!("velocity limit must be positive, got {}", l.velocity),
        ));
    }
    let kind = if j.joint_type == urdf_rs::JointType::Revolute {
        finite(
            src,
            "joint",
            &j.name,
            "limit/lower,upper",
            &[l.lower, l.upper],
        )?;
        if l.lower >= l.upper {
            return Err(bad(
                "limit",
                format!("lower {} is not below upper {}", l.lower, l.upper),
            ));
        }
        JointKind::Revolute {
            lower: l.lower,
            upper: l.upper,
        }
    } else {
        JointKind::Continuous
    };
    let (damping, friction) = j
        .dynamics
        .as_ref()
        .map_or((0.0, 0.0), |d| (d.damping, d.friction));
    finite(src, "joint", &j.name, "dynamics", &[damping, friction])?;
    if damping < 0.0 || friction < 0.0 {
        return Err(bad(
            "dynamics",
            "damping and friction must be non-negative".into(),
        ));
    }
    let inertial = link_inertial(src, child)?;
    if inertial.mass <= 0.0 {
        return Err(RobotModelError::BadInertial {
            source_name: src.to_string(),
            link: child.name.clone(),
            reason: "a moving link needs an <inertial> with positive mass".into(),
        });
    }
    let joint = JointModel {
        name: j.name.clone(),
        parent_from_joint: origin,
        axis,
        kind,
        effort_limit: l.effort,
        velocity_limit: l.velocity,
        damping,
        friction,
    };
    Ok((joint, inertial))
}

fn build(
    robot: &urdf_rs::Robot,
    src: &str,
    sidecar: Option<&Sidecar>,
) -> Result<RobotModel, RobotModelError> {
    let not_chain = |reason: String| RobotModelError::NotSerialChain {
        source_name: src.to_string(),
        reason,
    };
    let (links, child_joint, root) = serial_chain(robot, src, sidecar)?;
    let mut skipped = Vec::new();
    let mut out_links = vec![LinkModel {
        name: root.to_string(),
        inertial: link_inertial(src, links[root])?,
        collision: link_collision(src, links[root], sidecar, &mut skipped)?,
        visual: link_visual(src, links[root])?,
    }];
    let mut out_joints: Vec<JointModel> = Vec::new();
    // Pose of the current URDF link in the frame of the last chain link it is merged into.
    let mut merged_from_current = Isometry3::identity();
    let mut tool_name = root.to_string();
    let mut current = root;
    let mut visited = 1usize;
    while let Some(j) = child_joint.get(current) {
        visited += 1;
        if visited > robot.links.len() {
            return Err(not_chain("the joints form a loop".into()));
        }
        finite(
            src,
            "joint",
            &j.name,
            "origin",
            &[j.origin.xyz.0, j.origin.rpy.0].concat(),
        )?;
        let origin = merged_from_current * pose_of(&j.origin);
        let child = links[j.child.link.as_str()];
        match j.joint_type {
            urdf_rs::JointType::Fixed => {
                let last = out_links.last_mut().expect("chain has a root link");
                let inertial = link_inertial(src, child)?;
                if inertial.mass > 0.0 {
                    last.inertial =
                        combine_inertials(&last.inertial, &transform_inertial(&inertial, &origin));
                }
                for s in link_collision(src, child, sidecar, &mut skipped)? {
                    last.collision.push(transform_shape(&s, &origin));
                }
                for v in link_visual(src, child)? {
                    last.visual.push(VisualMesh {
                        link_from_mesh: origin * v.link_from_mesh,
                        ..v
                    });
                }
                merged_from_current = origin;
                tool_name = child.name.clone();
            }
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                let (joint, inertial) = moving_joint(src, j, origin, child)?;
                out_joints.push(joint);
                out_links.push(LinkModel {
                    name: child.name.clone(),
                    inertial,
                    collision: link_collision(src, child, sidecar, &mut skipped)?,
                    visual: link_visual(src, child)?,
                });
                merged_from_current = Isometry3::identity();
                tool_name = child.name.clone();
            }
            ref other => {
                return Err(RobotModelError::UnsupportedJoint {
                    source_name: src.to_string(),
                    joint: j.name.clone(),
                    joint_type: format!("{other:?}").to_lowercase(),
                });
            }
        }
        current = j.child.link.as_str();
    }
    if visited != robot.links.len() {
        return Err(not_chain(format!(
            "{} of {} links are not on the chain from root `{root}`",
            robot.links.len() - visited,
            robot.links.len()
        )));
    }
    if out_joints.is_empty() {
        return Err(RobotModelError::NoJoints {
            source_name: src.to_string(),
        });
    }
    Ok(RobotModel {
        name: robot.name.clone(),
        links: out_links,
        joints: out_joints,
        tool_name,
        last_link_from_tool: merged_from_current,
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        skipped_collision_meshes: skipped,
    })
}
