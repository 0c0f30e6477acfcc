//! nalgebra (f64) → Rerun (f32) conversions.

use nalgebra::{Isometry3, Point2, Point3, UnitQuaternion, Vector3};

#[inline]
pub(crate) fn p3(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

#[inline]
pub(crate) fn v3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

#[inline]
pub(crate) fn p2(p: &Point2<f64>) -> [f32; 2] {
    [p.x as f32, p.y as f32]
}

#[inline]
pub(crate) fn quat(q: &UnitQuaternion<f64>) -> rerun::Quaternion {
    let c = q.coords; // [i, j, k, w]
    rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32])
}

/// `parent_from_child` as a Rerun transform logged on the child entity.
#[inline]
pub(crate) fn transform(iso: &Isometry3<f64>) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(v3(&iso.translation.vector), quat(&iso.rotation))
}

/// Length, start point and rotation (+Z onto `b − a`) of a capsule between `a` and `b`.
pub(crate) fn capsule_frame(
    a: &Point3<f64>,
    b: &Point3<f64>,
) -> (f32, [f32; 3], rerun::Quaternion) {
    let d = b - a;
    let len = d.norm();
    let rot = if len > 0.0 {
        UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
            // Antiparallel to +Z: half a turn about x.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        })
    } else {
        UnitQuaternion::identity()
    };
    (len as f32, p3(a), quat(&rot))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_rotation_maps_z_onto_axis() {
        for (a, b) in [
            (Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 2.0)),
            (Point3::new(1.0, 0.0, 0.0), Point3::new(1.0, 0.0, -3.0)),
            (Point3::new(0.0, 1.0, 0.0), Point3::new(0.5, 1.5, 0.2)),
        ] {
            let (len, start, q) = capsule_frame(&a, &b);
            let [x, y, z, w] = q.xyzw();
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                f64::from(w),
                f64::from(x),
                f64::from(y),
                f64::from(z),
            ));
            let tip = Point3::from(Vector3::from(start.map(f64::from)))
                + q * Vector3::z() * f64::from(len);
            assert!((tip - b).norm() < 1e-5, "{tip} vs {b}");
        }
    }
}
