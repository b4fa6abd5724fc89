//! The centroidal angular-momentum matrix A_L (3 × (6 + n)): L_G = A_L·v, the angular momentum
//! of the whole robot about its CoM for the generalised velocity v (convention of
//! [`KinematicsData`], mimic columns folded), at one configuration. The IK's yaw-momentum task uses its z row.
//!
//! Column of a revolute joint with world axis a at origin o, moving the subtree S of its body
//! at unit rate (every body of S: ω = a, ċ_i = a × (c_i − o)), with c the whole-body CoM:
//!
//! ```text
//! L = Σ_S m_i (c_i − c) × (a × (c_i − o)) + Σ_S R_i I_i R_iᵀ a
//!   = a (k − h·(c + o) + m c·o) − (K a − h (c·a) − o (h·a) + m o (c·a)) + J a
//! ```
//!
//! with the subtree's mass m = Σ m_i, first moment h = Σ m_i c_i, second moment
//! K = Σ m_i c_i c_iᵀ (k = tr K) and rotational inertia J = Σ R_i I_i R_iᵀ, all world, summed
//! up the tree once per configuration (x × (a × y) = a (x·y) − y (x·a)). A prismatic joint
//! translates S along a: L = (h − m c) × a. The base's angular columns are those of the whole
//! tree rotating about the base origin; its linear columns vanish (Σ m_i (c_i − c) = 0).

use nalgebra::{Matrix3, Matrix3xX, Vector3};

use crate::kinematics::KinematicsData;
use crate::model::{CentroidalModel, JointMotion, RobotModel};

/// Subtree sums of one body (module doc), world.
#[derive(Clone, Copy, Debug)]
struct Subtree {
    /// m \[kg\].
    mass: f64,
    /// h \[kg·m\].
    moment: Vector3<f64>,
    /// K \[kg·m²\].
    second: Matrix3<f64>,
    /// J \[kg·m²\].
    inertia: Matrix3<f64>,
}

/// Workspace of [`MomentumJacobian::compute`]: the subtree sums, allocated once per model.
#[derive(Clone, Debug)]
pub struct MomentumJacobian {
    subtree: Vec<Subtree>,
}

impl MomentumJacobian {
    pub fn new(model: &RobotModel) -> Self {
        let zero = Subtree {
            mass: 0.0,
            moment: Vector3::zeros(),
            second: Matrix3::zeros(),
            inertia: Matrix3::zeros(),
        };
        MomentumJacobian { subtree: vec![zero; model.bodies.len()] }
    }

    /// A_L at the configuration of `data` into `out` (3 × `model.nv()`), overwritten; the
    /// rotational inertias from `centroidal` (built for `model`). Allocates nothing.
    ///
    /// Panics if `out` is not 3 × `model.nv()`.
    pub fn compute(
        &mut self,
        model: &RobotModel,
        centroidal: &CentroidalModel,
        data: &KinematicsData,
        out: &mut Matrix3xX<f64>,
    ) {
        assert_eq!(out.ncols(), model.nv(), "A_L has {} columns, need {}", out.ncols(), model.nv());
        let inertias = centroidal.body_inertias();
        for (b, body) in model.bodies.iter().enumerate() {
            let t = data.t_world_body(b);
            let c = t * nalgebra::Point3::from(body.com_body);
            let r = t.rotation.to_rotation_matrix();
            self.subtree[b] = Subtree {
                mass: body.mass,
                moment: body.mass * c.coords,
                second: body.mass * c.coords * c.coords.transpose(),
                inertia: r.matrix() * inertias[b] * r.matrix().transpose(),
            };
        }
        for b in (1..model.bodies.len()).rev() {
            if let Some(p) = model.bodies[b].parent {
                let s = self.subtree[b];
                let t = &mut self.subtree[p];
                t.mass += s.mass;
                t.moment += s.moment;
                t.second += s.second;
                t.inertia += s.inertia;
            }
        }
        let com = data.com();
        let rotation = |s: &Subtree, a: Vector3<f64>, o: Vector3<f64>| {
            let k = s.second.trace();
            a * (k - s.moment.dot(&(com + o)) + s.mass * com.dot(&o))
                - (s.second * a - s.moment * com.dot(&a) - o * s.moment.dot(&a)
                    + o * (s.mass * com.dot(&a)))
                + s.inertia * a
        };
        out.fill(0.0);
        let base = data.t_world_body(0).translation.vector;
        for k in 0..3 {
            let col = rotation(&self.subtree[0], Vector3::ith(k, 1.0), base);
            out.fixed_view_mut::<3, 1>(0, 3 + k).copy_from(&col);
        }
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            let Some(motion) = &body.motion else { continue };
            let t = data.t_world_body(b);
            let s = &self.subtree[b];
            let col = match motion {
                JointMotion::Revolute(axis) => {
                    rotation(s, t.rotation * axis.into_inner(), t.translation.vector)
                }
                JointMotion::Prismatic(axis) => {
                    (s.moment - s.mass * com).cross(&(t.rotation * axis.into_inner()))
                }
            };
            out.fixed_view_mut::<3, 1>(0, 6 + b - 1).copy_from(&col);
        }
        model.fold_mimic_columns(out);
    }

    /// The whole robot's rotational inertia about the vertical through its CoM, at the
    /// configuration of the last [`Self::compute`] \[kg·m²\]: Σ J_zz + m_i ((x_i − c_x)² +
    /// (y_i − c_y)²).
    pub fn yaw_inertia(&self, data: &KinematicsData) -> f64 {
        let s = &self.subtree[0];
        let c = data.com();
        s.inertia[(2, 2)] + s.second[(0, 0)] + s.second[(1, 1)]
            - 2.0 * (s.moment.x * c.x + s.moment.y * c.y)
            + s.mass * (c.x * c.x + c.y * c.y)
    }
}
