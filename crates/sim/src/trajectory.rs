//! Desired trajectories: the images of one rigid motion of the end-effector, so that zero image
//! error is reachable (NOTES §2), as the paper's experiments track circles (Figs. 5, 9).
//!
//! The end-effector origin runs on a circle of radius r about its pose at `center_q`, orientation
//! held; y_d(t) is the true camera's projection of the board features at that reference pose (the
//! "teach by showing" a real user would do). ẏ_d and ÿ_d are central differences of y_d over
//! h = 1e-4 s, accurate to O(h²) ≈ 1e-8 relative on this smooth motion.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Vector3};
use vs_control::DesiredSample;
use vs_robot::{CameraMounting, PoseDerivatives};
use vs_vision::Rig;

/// A Cartesian circle of the end-effector and its image.
#[derive(Clone, Debug)]
pub struct CircleTrajectory {
    centre: Isometry3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    radius: f64,
    period: f64,
    omega: f64,
    phase: f64,
    /// The held orientation's matrix and its inverse's (T's R for ETH and EIH), made once.
    r_eth: Matrix3<f64>,
    r_eih: Matrix3<f64>,
}

const H: f64 = 1e-4;

impl CircleTrajectory {
    /// A circle about `centre` (tool pose in the base frame) in the plane normal to `normal`.
    pub fn new(
        centre: Isometry3<f64>,
        normal: Vector3<f64>,
        radius: f64,
        period: f64,
        phase: f64,
    ) -> Self {
        let n = normal.normalize();
        let helper = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = n.cross(&helper).normalize();
        let e2 = n.cross(&e1);
        Self {
            centre,
            e1,
            e2,
            radius,
            period,
            omega: 2.0 * std::f64::consts::PI / period,
            phase,
            r_eth: *centre.rotation.to_rotation_matrix().matrix(),
            r_eih: *centre.rotation.inverse().to_rotation_matrix().matrix(),
        }
    }

    /// Period of one revolution (s).
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The reference tool pose at time t.
    pub fn tool_pose(&self, t: f64) -> Isometry3<f64> {
        let a = self.omega * t + self.phase;
        let offset = self.radius * (a.cos() * self.e1 + a.sin() * self.e2);
        Isometry3::from_parts(
            Translation3::from(self.centre.translation.vector + offset),
            self.centre.rotation,
        )
    }

    /// The reference tool position at time t.
    pub fn tool_position(&self, t: f64) -> Point3<f64> {
        Point3::from(self.tool_pose(t).translation.vector)
    }

    /// T of Table 1 at the reference pose of time t (no derivatives: the pose is given).
    fn transform(&self, rig: &Rig, t: f64) -> PoseDerivatives {
        let tool = self.tool_pose(t);
        // The orientation is held: its matrix is the one made at construction (the same bits).
        let (pose, r) = match rig.mounting().kind {
            CameraMounting::EyeToHand => (tool, self.r_eth),
            CameraMounting::EyeInHand => (tool.inverse(), self.r_eih),
        };
        PoseDerivatives {
            r,
            p: pose.translation.vector,
            dr: Vec::new(),
            dp: Vec::new(),
        }
    }

    /// y_d, ẏ_d, ÿ_d at time t through the true camera `rig`.
    pub fn sample(&self, rig: &Rig, t: f64) -> DesiredSample {
        let nf = rig.feature_count();
        let mut out = DesiredSample {
            y: Vec::with_capacity(nf),
            dy: Vec::with_capacity(nf),
            ddy: Vec::with_capacity(nf),
        };
        self.sample_into(rig, t, &mut out);
        out
    }

    /// [`Self::sample`] into `out`, reusing its buffers (the loop samples at every step).
    pub fn sample_into(&self, rig: &Rig, t: f64, out: &mut DesiredSample) {
        let (tc, tp, tm) = (
            self.transform(rig, t),
            self.transform(rig, t + H),
            self.transform(rig, t - H),
        );
        let nf = rig.feature_count();
        out.y.clear();
        out.dy.clear();
        out.ddy.clear();
        for i in 0..nf {
            let px = |tr: &PoseDerivatives| {
                let p = rig.project_feature_with(tr, i).pixel;
                [p.x, p.y]
            };
            let (c, a, b) = (px(&tc), px(&tp), px(&tm));
            out.y.push(c);
            out.dy
                .push([(a[0] - b[0]) / (2.0 * H), (a[1] - b[1]) / (2.0 * H)]);
            out.ddy.push([
                (a[0] - 2.0 * c[0] + b[0]) / (H * H),
                (a[1] - 2.0 * c[1] + b[1]) / (H * H),
            ]);
        }
    }
}
