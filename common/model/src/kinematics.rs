//! Forward kinematics, frame Jacobians and the whole-body CoM with its Jacobian.
//!
//! Configuration: the floating-base pose `t_world_base` (the root link's frame in world) and
//! the joint positions `q` (n).
//!
//! Velocity convention (6 + n generalised velocities `v`, used by every Jacobian here):
//! - `v[0..3]`: linear velocity of the base frame's origin, world axes \[m/s\];
//! - `v[3..6]`: angular velocity of the base, world axes \[rad/s\];
//! - `v[6..]`: joint velocities q̇ \[rad/s or m/s\].
//!
//! A frame Jacobian J (6 × (6 + n)) maps `v` to the frame's twist `[ṗ; ω]`: the linear
//! velocity of the frame's origin and its angular velocity, both in world axes (Pinocchio's
//! `LOCAL_WORLD_ALIGNED`). The CoM Jacobian (3 × (6 + n)) maps `v` to ċ in world.
//! With mimic joints every Jacobian has the mimic columns folded into their masters'
//! ([`RobotModel::fold_mimic_columns`]): it maps the independent velocities (a mimic joint's
//! entry of `v` is ignored), exact for any motion that keeps the mimic relation.
//! [`integrate`] is the matching exponential map.

use nalgebra::{Isometry3, Matrix3xX, Matrix6xX, Translation3, UnitQuaternion, Vector3};

use crate::model::{FrameId, JointMotion, RobotModel, joint_transform};
use crate::spatial::skew;

/// Mutable kinematic state of one configuration: every body pose and the CoM. Allocated once
/// for a model; [`KinematicsData::update`] allocates nothing.
#[derive(Clone, Debug)]
pub struct KinematicsData {
    t_world_body: Vec<Isometry3<f64>>,
    /// Σ m·c over each body's subtree, world \[kg·m\].
    subtree_moment: Vec<Vector3<f64>>,
    com: Vector3<f64>,
}

impl KinematicsData {
    /// Workspace for `model`, at the identity configuration until the first update.
    pub fn new(model: &RobotModel) -> Self {
        let nb = model.bodies.len();
        KinematicsData {
            t_world_body: vec![Isometry3::identity(); nb],
            subtree_moment: vec![Vector3::zeros(); nb],
            com: Vector3::zeros(),
        }
    }

    /// Forward kinematics of every body and the CoM at (`t_world_base`, `q`).
    ///
    /// Panics if `q.len()` is not `model.nq()`.
    pub fn update(&mut self, model: &RobotModel, t_world_base: &Isometry3<f64>, q: &[f64]) {
        assert_eq!(
            q.len(),
            model.nq(),
            "q has {} entries, the model {} joints",
            q.len(),
            model.nq()
        );
        self.t_world_body[0] = *t_world_base;
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            if let (Some(parent), Some(motion)) = (body.parent, &body.motion) {
                self.t_world_body[b] = self.t_world_body[parent]
                    * body.t_parent_joint
                    * joint_transform(motion, q[b - 1]);
            }
        }
        for (b, body) in model.bodies.iter().enumerate() {
            self.subtree_moment[b] =
                body.mass * (self.t_world_body[b] * nalgebra::Point3::from(body.com_body)).coords;
        }
        for b in (1..model.bodies.len()).rev() {
            if let Some(parent) = model.bodies[b].parent {
                let m = self.subtree_moment[b];
                self.subtree_moment[parent] += m;
            }
        }
        self.com = self.subtree_moment[0] / model.mass;
    }

    /// Pose of `frame` in world.
    pub fn t_world_frame(&self, model: &RobotModel, frame: FrameId) -> Isometry3<f64> {
        let f = &model.frames[frame.0];
        self.t_world_body[f.body] * f.t_body_frame
    }

    /// Whole-body CoM in world \[m\].
    pub fn com(&self) -> Vector3<f64> {
        self.com
    }

    /// Pose of body `b` (model order) in world.
    pub(crate) fn t_world_body(&self, b: usize) -> &Isometry3<f64> {
        &self.t_world_body[b]
    }

    /// The frame Jacobian of `frame` (see the module doc for the convention) into `j`
    /// (6 × (6 + n)), overwritten.
    ///
    /// Panics if `j` is not 6 × `model.nv()`.
    pub fn frame_jacobian(&self, model: &RobotModel, frame: FrameId, j: &mut Matrix6xX<f64>) {
        assert_eq!(
            j.ncols(),
            model.nv(),
            "Jacobian has {} columns, need {}",
            j.ncols(),
            model.nv()
        );
        j.fill(0.0);
        let f = &model.frames[frame.0];
        let p = (self.t_world_body[f.body] * f.t_body_frame).translation.vector;
        let p_base = self.t_world_body[0].translation.vector;
        let lever = skew(&(p - p_base));
        for k in 0..3 {
            j[(k, k)] = 1.0;
            j[(k + 3, k + 3)] = 1.0;
            for c in 0..3 {
                // ṗ = v_base + ω × (p − p_base) = v_base − [p − p_base]× ω
                j[(k, 3 + c)] = -lever[(k, c)];
            }
        }
        let mut b = f.body;
        while let (Some(parent), Some(motion)) = (model.bodies[b].parent, &model.bodies[b].motion) {
            let t = &self.t_world_body[b];
            let col = 6 + b - 1;
            match motion {
                JointMotion::Revolute(axis) => {
                    let a = t.rotation * axis.into_inner();
                    let lin = a.cross(&(p - t.translation.vector));
                    j.fixed_view_mut::<3, 1>(0, col).copy_from(&lin);
                    j.fixed_view_mut::<3, 1>(3, col).copy_from(&a);
                }
                JointMotion::Prismatic(axis) => {
                    let a = t.rotation * axis.into_inner();
                    j.fixed_view_mut::<3, 1>(0, col).copy_from(&a);
                }
            }
            b = parent;
        }
        model.fold_mimic_columns(j);
    }

    /// The CoM Jacobian (3 × (6 + n)) into `j`, overwritten.
    ///
    /// Panics if `j` is not 3 × `model.nv()`.
    pub fn com_jacobian(&self, model: &RobotModel, j: &mut Matrix3xX<f64>) {
        assert_eq!(
            j.ncols(),
            model.nv(),
            "Jacobian has {} columns, need {}",
            j.ncols(),
            model.nv()
        );
        let lever = skew(&(self.com - self.t_world_body[0].translation.vector));
        for k in 0..3 {
            for c in 0..3 {
                j[(k, c)] = if k == c { 1.0 } else { 0.0 };
                j[(k, 3 + c)] = -lever[(k, c)];
            }
        }
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            let Some(motion) = &body.motion else { continue };
            let t = &self.t_world_body[b];
            // ċ = Σ over the subtree: a × (m_i c_i − m_i o) / M for a rotation about axis a at o.
            let col = match motion {
                JointMotion::Revolute(axis) => (t.rotation * axis.into_inner())
                    .cross(&(self.subtree_moment[b] - body.subtree_mass * t.translation.vector)),
                JointMotion::Prismatic(axis) => {
                    (t.rotation * axis.into_inner()) * body.subtree_mass
                }
            } / model.mass;
            j.fixed_view_mut::<3, 1>(0, 6 + b - 1).copy_from(&col);
        }
        model.fold_mimic_columns(j);
    }
}

/// Apply the generalised displacement `delta` = v·dt (convention of the module doc) to the
/// configuration: p_base += δ_lin, R_base ← exp(δ_ang)·R_base, q += δ_q.
pub fn integrate(t_world_base: &mut Isometry3<f64>, q: &mut [f64], delta: &[f64]) {
    assert_eq!(delta.len(), q.len() + 6, "delta has {} entries, need {}", delta.len(), q.len() + 6);
    let lin = Vector3::new(delta[0], delta[1], delta[2]);
    let ang = Vector3::new(delta[3], delta[4], delta[5]);
    let rotation = UnitQuaternion::from_scaled_axis(ang) * t_world_base.rotation;
    *t_world_base = Isometry3::from_parts(
        Translation3::from(t_world_base.translation.vector + lin),
        UnitQuaternion::new_normalize(rotation.into_inner()),
    );
    for (qi, d) in q.iter_mut().zip(&delta[6..]) {
        *qi += d;
    }
}
