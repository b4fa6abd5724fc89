//! Synchronisation of the two planes (Ruscelli et al. 2021, sec. 5, Fig. 3-4): α_lat is
//! driven by α_sag, the ZMP preview window is built from the footholds the sagittal plane
//! plans, and the lateral CoM is joined with the sagittal reference into the full Cartesian
//! reference (CoM, both feet 6-D, waist orientation) in the world frame.
//!
//! The sync service calls [`Sync::preview`] on every `GaitState`; the lateral service calls
//! [`compose`] after its preview-control update, so one tick flows footstep → sync →
//! lateral → wbik without a round trip.

use nalgebra::Vector2;
use wpg_common::geometry::{left_normal, tangent, yaw_quaternion};
use wpg_common::msgs::{
    CartesianRef, FootPose, GaitState, LateralInput, LateralState, Pose, PreviewWindow,
    SagittalState, ZmpSegment, ZmpTail,
};

/// Why a gait state cannot be turned into a preview window.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SyncError {
    #[error("phase tick {tick} is outside 1..={ticks}")]
    PhaseTick { tick: u32, ticks: u32 },
    #[error("the ZMP plan is empty")]
    EmptyPlan,
    #[error("ZMP plan segment {index} is invalid: {reason}")]
    BadSegment { index: usize, reason: String },
    #[error("an alternating tail needs at least two segments")]
    ShortTail,
}

/// Lateral phase α_lat ∈ (0, 1] (sec. 5): the progress of the current support phase,
/// driven by the sagittal phase. In every step α_sag runs monotonically from α_sag^min to
/// α_sag^max along the CoM path planned at lift-off; α_lat is the time fraction at which
/// that plan reaches the current α_sag, so the window slides uniformly in time even where
/// α_sag itself accelerates (start, stop, stride changes) — the condition the appendix asks
/// for. With the open-loop sagittal plan this is `phase_tick / phase_ticks`.
pub fn alpha_lat(s: &SagittalState) -> f64 {
    if s.phase_ticks == 0 { 1.0 } else { f64::from(s.phase_tick) / f64::from(s.phase_ticks) }
}

/// Builds preview windows of a fixed horizon.
#[derive(Clone, Debug)]
pub struct Sync {
    horizon: u32,
}

impl Sync {
    /// `horizon`: N, the preview length of the lateral controller [samples].
    pub fn new(horizon: u32) -> Self {
        Sync { horizon }
    }

    pub fn horizon(&self) -> u32 {
        self.horizon
    }

    /// One tick: α_lat from α_sag and the ZMP preview window from the footholds (sec. 5):
    /// first the current stance foot until the impact, then the swing foot's goal, then the
    /// repeating left/right tail (or the feet midpoint when the walk ends). `out` is
    /// overwritten, its allocations reused.
    pub fn preview(&self, gait: &GaitState, out: &mut LateralInput) -> Result<(), SyncError> {
        let s = &gait.sagittal;
        let plan = &gait.zmp_plan;
        if plan.segments.is_empty() {
            return Err(SyncError::EmptyPlan);
        }
        for (index, seg) in plan.segments.iter().enumerate() {
            if !seg.zmp.is_finite() || seg.ticks == 0 {
                return Err(SyncError::BadSegment {
                    index,
                    reason: format!("zmp {} m over {} ticks", seg.zmp, seg.ticks),
                });
            }
        }
        if plan.tail == ZmpTail::Alternate && plan.segments.len() < 2 {
            return Err(SyncError::ShortTail);
        }
        let first = plan.segments[0];
        if s.phase_tick == 0 || s.phase_tick > s.phase_ticks || s.phase_ticks != first.ticks {
            return Err(SyncError::PhaseTick { tick: s.phase_tick, ticks: s.phase_ticks });
        }
        let alpha = alpha_lat(s);
        // Samples of the current support phase already behind us: the window slides with α_lat.
        let behind = (alpha * f64::from(first.ticks)).round() as u32 - 1;

        let window = &mut out.window;
        window.horizon = self.horizon;
        window.segments.clear();
        let mut filled = 0u32;
        let mut push = |zmp: f64, ticks: u32, window: &mut PreviewWindow| -> bool {
            let take = ticks.min(self.horizon - filled);
            if take > 0 {
                window.segments.push(ZmpSegment { zmp, ticks: take });
                filled += take;
            }
            filled == self.horizon
        };
        let mut done = push(first.zmp, first.ticks - behind, window);
        for seg in &plan.segments[1..] {
            if done {
                break;
            }
            done = push(seg.zmp, seg.ticks, window);
        }
        let k = plan.segments.len();
        let mut i = 0usize;
        while !done {
            let seg = match plan.tail {
                ZmpTail::Hold => plan.segments[k - 1],
                ZmpTail::Alternate => plan.segments[k - 2 + i % 2],
            };
            done = push(seg.zmp, seg.ticks, window);
            i += 1;
        }
        out.header.clone_from(&gait.header);
        out.sagittal.clone_from(s);
        out.alpha_lat = alpha;
        out.plan_version = gait.plan_version;
        Ok(())
    }
}

fn foot_pose(f: &FootPose) -> Pose {
    Pose { position: [f.x, f.y, f.z], orientation: yaw_quaternion(f.yaw) }
}

/// Join the lateral CoM with the sagittal reference (DESIGN §2): the CoM is the sagittal CoM
/// point plus the lateral swing along the path's left normal n(ψ),
/// c = c_sag + (y − y_origin)·n(ψ), ċ = ċ_sag + ẏ·n(ψ) − (y − y_origin)·ψ̇·t(ψ),
/// at the constant height `com_z`; feet and waist (yaw = heading) come from the sagittal plane.
pub fn compose(input: &LateralInput, lateral: &LateralState, out: &mut CartesianRef) {
    let s = &input.sagittal;
    let n = left_normal(s.heading);
    let t = tangent(s.heading);
    let e = lateral.y - s.lateral_origin;
    let com = Vector2::from(s.com_sag) + n * e;
    let com_vel = Vector2::from(s.com_sag_vel) + n * lateral.y_vel - t * (e * s.heading_rate);
    out.header.clone_from(&input.header);
    out.sagittal.clone_from(s);
    out.alpha_lat = input.alpha_lat;
    out.lateral = *lateral;
    out.com = [com.x, com.y, s.com_z];
    out.com_vel = [com_vel.x, com_vel.y, 0.0];
    out.t_world_lsole = foot_pose(&s.lfoot);
    out.t_world_rsole = foot_pose(&s.rfoot);
    out.waist_orientation = yaw_quaternion(s.heading);
}

#[cfg(test)]
mod tests {
    use super::*;
    use wpg_common::msgs::{Header, Support, WalkState, ZmpPlan};

    fn sagittal(phase_tick: u32, phase_ticks: u32) -> SagittalState {
        let foot = FootPose { x: 0.0, y: 0.1, z: 0.0, yaw: 0.0 };
        SagittalState {
            state: WalkState::Walking,
            step: 3,
            support: Support::Single(wpg_common::msgs::Side::Left),
            alpha_sag: 0.0,
            alpha_sag_min: -0.08,
            alpha_sag_max: 0.08,
            phase_tick,
            phase_ticks,
            heading: 0.0,
            heading_rate: 0.0,
            com_sag: [0.0, 0.0],
            com_sag_vel: [0.35, 0.0],
            com_sag_acc: [0.0, 0.0],
            com_z: 0.9,
            lateral_origin: 0.0,
            lfoot: foot,
            rfoot: FootPose { y: -0.1, ..foot },
            stride_cmd: 0.28,
            feet_distance_cmd: 0.2,
        }
    }

    fn gait(phase_tick: u32, tail: ZmpTail, segments: Vec<ZmpSegment>) -> GaitState {
        GaitState {
            header: Header::new("r", 10, 0.01, 0),
            sagittal: sagittal(phase_tick, segments[0].ticks),
            zmp_plan: ZmpPlan { segments, tail },
            plan_version: 1,
        }
    }

    fn empty_input() -> LateralInput {
        LateralInput {
            header: Header::new("r", 0, 0.01, 0),
            sagittal: sagittal(1, 1),
            alpha_lat: 0.0,
            window: PreviewWindow { segments: Vec::new(), horizon: 0 },
            plan_version: 0,
        }
    }

    #[test]
    fn window_slides_with_alpha_lat_and_repeats_the_tail() {
        let seg = |zmp, ticks| ZmpSegment { zmp, ticks };
        let g = gait(11, ZmpTail::Alternate, vec![seg(0.1, 40), seg(-0.1, 40), seg(0.1, 40)]);
        let sync = Sync::new(200);
        let mut out = empty_input();
        sync.preview(&g, &mut out).unwrap();
        let y = out.window.samples();
        assert_eq!(y.len(), 200);
        // 30 samples of the stance left (ticks 11..=40), then 40 of the goal, then alternation.
        assert!(y[..30].iter().all(|&v| v == 0.1));
        assert!(y[30..70].iter().all(|&v| v == -0.1));
        assert!(y[70..110].iter().all(|&v| v == 0.1));
        assert!(y[110..150].iter().all(|&v| v == -0.1));
        assert!(y[150..190].iter().all(|&v| v == 0.1));
        assert!(y[190..].iter().all(|&v| v == -0.1));
        assert!((out.alpha_lat - 11.0 / 40.0).abs() < 1e-15);
        // At the impact tick only one stance sample remains.
        let g = gait(40, ZmpTail::Alternate, vec![seg(0.1, 40), seg(-0.1, 40)]);
        sync.preview(&g, &mut out).unwrap();
        assert_eq!(out.window.segments[0], seg(0.1, 1));
        assert_eq!(out.window.segments[1], seg(-0.1, 40));
    }

    #[test]
    fn hold_tail_and_malformed_plans() {
        let seg = |zmp, ticks| ZmpSegment { zmp, ticks };
        let sync = Sync::new(50);
        let mut out = empty_input();
        sync.preview(&gait(1, ZmpTail::Hold, vec![seg(0.1, 10), seg(0.0, 1)]), &mut out).unwrap();
        let y = out.window.samples();
        assert!(y[..10].iter().all(|&v| v == 0.1) && y[10..].iter().all(|&v| v == 0.0));
        let bad = gait(1, ZmpTail::Hold, vec![seg(f64::NAN, 10)]);
        assert!(matches!(
            sync.preview(&bad, &mut out),
            Err(SyncError::BadSegment { index: 0, .. })
        ));
        let bad = gait(11, ZmpTail::Hold, vec![seg(0.0, 10)]);
        assert_eq!(sync.preview(&bad, &mut out), Err(SyncError::PhaseTick { tick: 11, ticks: 10 }));
        let bad = gait(1, ZmpTail::Alternate, vec![seg(0.0, 10)]);
        assert_eq!(sync.preview(&bad, &mut out), Err(SyncError::ShortTail));
    }

    #[test]
    fn composition_rotates_the_lateral_swing_with_the_heading() {
        let mut input = empty_input();
        input.sagittal.heading = std::f64::consts::FRAC_PI_2; // walking along +y
        input.sagittal.heading_rate = 0.5;
        input.sagittal.com_sag = [1.0, 2.0];
        input.sagittal.com_sag_vel = [0.0, 0.3];
        input.sagittal.lateral_origin = 0.01;
        let lat = LateralState {
            y: 0.03,
            y_vel: 0.1,
            y_acc: 0.0,
            zmp: 0.0,
            zmp_ref: 0.0,
            jerk: 0.0,
            jerk_fb: 0.0,
            jerk_ff: 0.0,
        };
        let mut out = CartesianRef {
            header: Header::new("r", 0, 0.01, 0),
            sagittal: input.sagittal.clone(),
            alpha_lat: 0.0,
            lateral: lat,
            com: [0.0; 3],
            com_vel: [0.0; 3],
            t_world_lsole: foot_pose(&input.sagittal.lfoot),
            t_world_rsole: foot_pose(&input.sagittal.rfoot),
            waist_orientation: [0.0, 0.0, 0.0, 1.0],
        };
        compose(&input, &lat, &mut out);
        // left of +y is −x: the CoM is 0.02 m towards −x.
        assert!((out.com[0] - 0.98).abs() < 1e-15 && (out.com[1] - 2.0).abs() < 1e-15);
        assert_eq!(out.com[2], 0.9);
        // ċ = (0, 0.3) + 0.1·(−1, 0) − 0.02·0.5·(0, 1)
        assert!((out.com_vel[0] + 0.1).abs() < 1e-15 && (out.com_vel[1] - 0.29).abs() < 1e-15);
    }
}
