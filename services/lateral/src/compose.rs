//! The lateral stage's output (docs/design.md §2): after its preview-control update, the lateral
//! service joins the controller's CoM with the sagittal reference the sync service forwarded
//! into the full Cartesian reference (CoM, both feet 6-D, waist orientation) in the world frame,
//! so one tick flows footstep → sync → lateral → wbik without a round trip.

use wpg_common::geometry::yaw_quaternion;
use wpg_common::msgs::{CartTableState, CartesianRef, FootPose, LateralInput, Pose};

fn foot_pose(f: &FootPose) -> Pose {
    Pose { position: [f.x, f.y, f.z], orientation: yaw_quaternion(f.yaw) }
}

/// Join the preview controller's CoM with the sagittal reference (docs/design.md §2): the CoM is
/// the cart-table CoM pattern plus the second stage's multibody compensation, on both axes, at
/// the constant height `com_z`; feet and waist yaw come from the sagittal plane.
pub fn compose(
    input: &LateralInput,
    cart_table: &CartTableState,
    compensation: &CartTableState,
    out: &mut CartesianRef,
) {
    let s = &input.sagittal;
    out.header.clone_from(&input.header);
    out.sagittal.clone_from(s);
    out.alpha_lat = input.alpha_lat;
    out.cart_table = *cart_table;
    out.compensation = *compensation;
    let (c, d) = (cart_table, compensation);
    out.com = [c.com[0] + d.com[0], c.com[1] + d.com[1], s.com_z];
    out.com_vel = [c.com_vel[0] + d.com_vel[0], c.com_vel[1] + d.com_vel[1], 0.0];
    out.t_world_lsole = foot_pose(&s.lfoot);
    out.t_world_rsole = foot_pose(&s.rfoot);
    out.waist_orientation = yaw_quaternion(s.waist_yaw);
}

#[cfg(test)]
mod tests {
    use super::*;
    use wpg_common::msgs::{Header, SagittalState};

    #[test]
    fn composition_takes_the_cart_table_com_and_the_sagittal_feet() {
        let foot = FootPose { x: 0.0, y: 0.1, z: 0.0, yaw: 0.0 };
        let sagittal = SagittalState {
            com_z: 0.9,
            lfoot: foot,
            rfoot: FootPose { y: -0.1, ..foot },
            waist_yaw: std::f64::consts::FRAC_PI_2,
            ..SagittalState::default()
        };
        let input = LateralInput::empty(Header::new("r", 0, 0.01, 0), sagittal, 0);
        let ct =
            CartTableState { com: [0.98, 2.0], com_vel: [-0.1, 0.29], ..CartTableState::default() };
        let mut out = CartesianRef::empty(Header::new("r", 0, 0.01, 0), input.sagittal.clone());
        let comp = CartTableState {
            com: [0.01, -0.005],
            com_vel: [0.02, 0.0],
            ..CartTableState::default()
        };
        compose(&input, &ct, &CartTableState::default(), &mut out);
        assert_eq!(out.com, [0.98, 2.0, 0.9]);
        assert_eq!(out.com_vel, [-0.1, 0.29, 0.0]);
        // The second stage's offset adds to the pattern.
        compose(&input, &ct, &comp, &mut out);
        assert_eq!(out.com, [0.99, 1.995, 0.9]);
        assert!((out.com_vel[0] + 0.08).abs() < 1e-15 && out.com_vel[1] == 0.29);
        assert_eq!(out.compensation, comp);
        assert_eq!(out.t_world_lsole.position, [0.0, 0.1, 0.0]);
        // the waist yaw: quaternion of a quarter turn about z
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (out.waist_orientation[2] - h).abs() < 1e-15
                && (out.waist_orientation[3] - h).abs() < 1e-15
        );
    }
}
