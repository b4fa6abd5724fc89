//! Helpers shared by the integration tests and the benchmark: IK references (the home stance,
//! a synthetic stepping trajectory). Robot loading and random postures are
//! `wpg_model::test_support`.
#![allow(dead_code)] // each test binary uses a different subset

use wpg_common::geometry::min_jerk;
use wpg_common::msgs::{CartesianRef, Header, Pose, SagittalState};
use wpg_common::robot::GaitGeometry;

fn identity_pose(p: [f64; 3]) -> Pose {
    Pose { position: p, orientation: [0.0, 0.0, 0.0, 1.0] }
}

fn foot_at(p: [f64; 3]) -> Pose {
    identity_pose(p)
}

/// A reference that holds the home stance: CoM at home, soles at home, waist level.
pub fn home_reference(g: &GaitGeometry) -> CartesianRef {
    let foot = |f: &wpg_common::msgs::FootPose| foot_at([f.x, f.y, f.z]);
    let sagittal = SagittalState {
        com_sag: [g.home_com[0], g.home_com[1]],
        com_z: g.home_com[2],
        lfoot: g.home_lsole,
        rfoot: g.home_rsole,
        feet_distance_cmd: g.home_feet_distance(),
        ..SagittalState::default()
    };
    let mut r = CartesianRef::empty(Header::new("test", 0, 0.01, 0), sagittal);
    r.com = g.home_com;
    r.t_world_lsole = foot(&g.home_lsole);
    r.t_world_rsole = foot(&g.home_rsole);
    r
}

/// Synthetic straight walking at the paper's numbers: 0.4 s steps, 0.28 m stride (each foot
/// lands 0.14 m ahead of the other), CoM at 0.35 m/s forward (reached by a linear velocity
/// ramp over the first, half-length step) with a ±2 cm lateral sway towards the stance
/// foot, swing foot on a min-jerk path in x with a 5 cm apex (64·τ³(1−τ)³ profile, zero
/// velocity and acceleration at lift-off and touch-down). The right foot swings first. The
/// CoM is above the stance ankle at mid-step from the second step on.
pub struct Stepping {
    pub geometry: GaitGeometry,
    pub dt: f64,
    pub step_ticks: u64,
    pub stride: f64,
    pub clearance: f64,
    pub sway: f64,
    pub com_speed: f64,
}

impl Stepping {
    pub fn paper(geometry: GaitGeometry, dt: f64) -> Self {
        Stepping {
            geometry,
            dt,
            step_ticks: 40,
            stride: 0.28,
            clearance: 0.05,
            sway: 0.02,
            com_speed: 0.35,
        }
    }

    /// The reference of tick `tick` (t = tick·dt).
    pub fn reference(&self, tick: u64) -> CartesianRef {
        let g = &self.geometry;
        let mut r = home_reference(g);
        r.header = Header::new("test", tick, self.dt, 0);
        let t = tick as f64 * self.dt;
        let d = self.step_ticks as f64 * self.dt;
        let k = tick / self.step_ticks;
        let tau = (tick % self.step_ticks) as f64 / self.step_ticks as f64;
        let half = 0.5 * self.stride;
        // CoM: velocity ramp over the first step, then constant speed.
        let x = if t < d {
            self.com_speed * t * t / (2.0 * d)
        } else {
            self.com_speed * (d / 2.0 + t - d)
        };
        let x_vel = if t < d { self.com_speed * t / d } else { self.com_speed };
        let right_swings = k.is_multiple_of(2);
        let toward_stance = if right_swings { 1.0 } else { -1.0 };
        let phase = std::f64::consts::PI * tau;
        r.com = [
            g.home_com[0] + x,
            g.home_com[1] + toward_stance * self.sway * phase.sin(),
            g.home_com[2],
        ];
        r.com_vel =
            [x_vel, toward_stance * self.sway * std::f64::consts::PI / d * phase.cos(), 0.0];
        // Feet: step k lands the swing foot at (k+1)·stride/2; it lifted off from the
        // landing of step k−2, the stance foot stands on the landing of step k−1.
        let landing = |step: i64| if step < 0 { 0.0 } else { half * (step + 1) as f64 };
        let k = k as i64;
        let (s, _, _) = min_jerk(tau);
        let swing_x = landing(k - 2) + (landing(k) - landing(k - 2)) * s;
        let swing_z = self.clearance * 64.0 * (tau * (1.0 - tau)).powi(3);
        let stance_x = landing(k - 1);
        let (swing, stance) = if right_swings {
            (&g.home_rsole, &g.home_lsole)
        } else {
            (&g.home_lsole, &g.home_rsole)
        };
        let swing_pose = foot_at([swing.x + swing_x, swing.y, swing.z + swing_z]);
        let stance_pose = foot_at([stance.x + stance_x, stance.y, stance.z]);
        if right_swings {
            r.t_world_rsole = swing_pose;
            r.t_world_lsole = stance_pose;
        } else {
            r.t_world_lsole = swing_pose;
            r.t_world_rsole = stance_pose;
        }
        r
    }
}
