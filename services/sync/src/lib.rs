//! Synchronisation of the two planes (Ruscelli et al. 2021, sec. 5, Fig. 3-4): α_lat is
//! driven by α_sag, and the ZMP preview window is built from the footholds the sagittal plane
//! plans; [`lateral_offset`] measures a point in the lateral plane of the walking frame.
//!
//! The sync stage ([`SyncStage`]) calls [`Synchronizer::preview`] on every `GaitState` and
//! forwards the window with the sagittal reference; the lateral stage joins its preview
//! controller's CoM with that reference (`wpg_lateral::compose`), so one tick flows
//! footstep → sync → lateral → wbik without a round trip.

mod stage;

pub use stage::SyncStage;

use nalgebra::Vector2;
use wpg_common::geometry::left_normal;
use wpg_common::msgs::{GaitState, LateralInput, SagittalState, ZmpSegment};

/// Why a gait state cannot be turned into a preview window.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SyncError {
    #[error("phase tick {tick} is outside 1..={ticks}")]
    PhaseTick { tick: u32, ticks: u32 },
    #[error("the ZMP plan is empty")]
    EmptyPlan,
    #[error("ZMP plan segment {index} is invalid: {reason}")]
    BadSegment { index: usize, reason: String },
    #[error("the ZMP plan covers {covered} ticks, less than the current phase's {phase}")]
    ShortPlan { covered: u64, phase: u32 },
}

/// Lateral phase α_lat ∈ (0, 1\] (sec. 5): the progress of the current support phase,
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
pub struct Synchronizer {
    horizon: u32,
}

impl Synchronizer {
    /// `horizon`: N, the preview length of the lateral controller \[samples\].
    pub fn new(horizon: u32) -> Self {
        Synchronizer { horizon }
    }

    pub fn horizon(&self) -> u32 {
        self.horizon
    }

    /// One tick: α_lat from α_sag and the ZMP preview window from the footholds (sec. 5): the
    /// plan from the first tick of the current support phase, slid by α_lat — the current
    /// stance, the next footholds, held at the last one's end when the plan is shorter than
    /// the horizon. `out` is overwritten, its allocations reused.
    pub fn preview(&self, gait: &GaitState, out: &mut LateralInput) -> Result<(), SyncError> {
        let s = &gait.sagittal;
        let plan = &gait.zmp_plan;
        if plan.segments.is_empty() {
            return Err(SyncError::EmptyPlan);
        }
        let n = plan.segments.len();
        for (index, seg) in plan.segments.iter().chain(&plan.compensation).enumerate() {
            let finite = seg.start.iter().chain(&seg.end).all(|v| v.is_finite());
            if !finite || seg.ticks == 0 {
                let what = if index < n { "ZMP plan" } else { "compensation" };
                return Err(SyncError::BadSegment {
                    index: if index < n { index } else { index - n },
                    reason: format!(
                        "{what} piece from {:?} to {:?} m over {} ticks",
                        seg.start, seg.end, seg.ticks
                    ),
                });
            }
        }
        if s.phase_tick == 0 || s.phase_tick > s.phase_ticks {
            return Err(SyncError::PhaseTick { tick: s.phase_tick, ticks: s.phase_ticks });
        }
        let covered: u64 = plan.segments.iter().map(|g| u64::from(g.ticks)).sum();
        if covered < u64::from(s.phase_ticks) {
            return Err(SyncError::ShortPlan { covered, phase: s.phase_ticks });
        }
        let alpha = alpha_lat(s);
        // Samples of the current support phase already behind us: the window slides with α_lat.
        let behind = (alpha * f64::from(s.phase_ticks)).round() as u32 - 1;

        let window = &mut out.window;
        window.horizon = self.horizon;
        slide(&plan.segments, behind, self.horizon, None, &mut window.segments);
        window.compensation.clear();
        if !plan.compensation.is_empty() {
            slide(
                &plan.compensation,
                behind,
                self.horizon,
                Some([0.0; 2]),
                &mut window.compensation,
            );
        }
        out.header.clone_from(&gait.header);
        out.sagittal.clone_from(s);
        out.alpha_lat = alpha;
        out.plan_version = gait.plan_version;
        Ok(())
    }
}

/// Lateral coordinate of world point `p` \[m\] in the walking frame of `s`: its offset from the
/// template CoM point along the path's left normal n(ψ) \[m\] — the paper's lateral plane
/// (sec. 4, Fig. 12), where the sole centres sit at ±d/2 and the CoM swings between them.
pub fn lateral_offset(s: &SagittalState, p: [f64; 2]) -> f64 {
    (Vector2::from(p) - Vector2::from(s.com_sag)).dot(&left_normal(s.heading))
}

/// The `horizon` samples of `plan` after its first `behind` into `out` (overwritten): the
/// pieces cut to the window, then `beyond` (default: the last value) for what the plan does
/// not cover.
fn slide(
    plan: &[ZmpSegment],
    mut behind: u32,
    horizon: u32,
    beyond: Option<[f64; 2]>,
    out: &mut Vec<ZmpSegment>,
) {
    out.clear();
    let mut filled = 0u32;
    let mut last = plan.first().map_or([0.0; 2], |s| s.start);
    for seg in plan {
        if filled == horizon {
            break;
        }
        if behind >= seg.ticks {
            behind -= seg.ticks;
            last = seg.end;
            continue;
        }
        let rest = seg.skip(behind);
        behind = 0;
        let take = rest.ticks.min(horizon - filled);
        let piece = if take == rest.ticks {
            rest
        } else {
            ZmpSegment { start: rest.start, end: rest.sample(take - 1), ticks: take }
        };
        out.push(piece);
        filled += take;
        last = piece.end;
    }
    if filled < horizon {
        out.push(ZmpSegment::hold(beyond.unwrap_or(last), horizon - filled));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wpg_common::msgs::{FootPose, Header, PreviewWindow, Support, WalkState, ZmpPlan};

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
            waist_yaw: 0.0,
            waist_yaw_rate: 0.0,
            com_sag: [0.0, 0.0],
            com_sag_vel: [0.35, 0.0],
            com_sag_acc: [0.0, 0.0],
            com_z: 0.9,
            lfoot: foot,
            rfoot: FootPose { y: -0.1, ..foot },
            stride_cmd: 0.28,
            feet_distance_cmd: 0.2,
        }
    }

    fn gait(phase_tick: u32, phase_ticks: u32, segments: Vec<ZmpSegment>) -> GaitState {
        GaitState {
            header: Header::new("r", 10, 0.01, 0),
            sagittal: sagittal(phase_tick, phase_ticks),
            zmp_plan: ZmpPlan { segments, compensation: Vec::new(), footholds: Vec::new() },
            plan_version: 1,
        }
    }

    fn empty_input() -> LateralInput {
        LateralInput {
            header: Header::new("r", 0, 0.01, 0),
            sagittal: sagittal(1, 1),
            alpha_lat: 0.0,
            window: PreviewWindow { segments: Vec::new(), compensation: Vec::new(), horizon: 0 },
            plan_version: 0,
        }
    }

    fn ramp(start: [f64; 2], end: [f64; 2], ticks: u32) -> ZmpSegment {
        ZmpSegment { start, end, ticks }
    }

    #[test]
    fn window_slides_with_alpha_lat_across_pieces_and_holds_the_end() {
        // A step of 40 ticks: 8 of double-support ramp, 32 along the sole; then a next step.
        let plan = vec![
            ramp([0.0, -0.1], [0.0, 0.1], 8),
            ramp([0.0, 0.1], [0.1, 0.1], 32),
            ramp([0.1, 0.1], [0.1, -0.1], 8),
            ramp([0.1, -0.1], [0.2, -0.1], 32),
        ];
        let sync = Synchronizer::new(200);
        let mut out = empty_input();
        // Tick 11 of the step: 10 samples behind, i.e. the ramp along the sole from its 3rd.
        sync.preview(&gait(11, 40, plan.clone()), &mut out).unwrap();
        let y = out.window.samples();
        assert_eq!(y.len(), 200);
        let direct: Vec<[f64; 2]> =
            plan.iter().flat_map(|s| (0..s.ticks).map(|j| s.sample(j))).collect();
        for i in 0..70 {
            assert!((y[i][0] - direct[i + 10][0]).abs() < 1e-15, "{i}");
            assert!((y[i][1] - direct[i + 10][1]).abs() < 1e-15, "{i}");
        }
        // Beyond the plan: its last value held.
        assert!(y[70..].iter().all(|p| *p == [0.2, -0.1]));
        assert!((out.alpha_lat - 11.0 / 40.0).abs() < 1e-15);
        // A ramp sample by sample: linear from start (excluded) to end (included).
        assert_eq!(plan[0].sample(7), [0.0, 0.1]);
        assert!((plan[0].sample(3)[1] - 0.0).abs() < 1e-15);
        // At the first tick of a step nothing is behind.
        sync.preview(&gait(1, 40, plan.clone()), &mut out).unwrap();
        assert_eq!(out.window.segments[0], plan[0]);
        // A window shorter than the plan cuts the last piece it reaches.
        let short = Synchronizer::new(50);
        short.preview(&gait(1, 40, plan.clone()), &mut out).unwrap();
        assert_eq!(out.window.segments.len(), 4);
        assert_eq!(out.window.segments[3], ramp([0.1, -0.1], plan[3].sample(1), 2));
    }

    #[test]
    fn malformed_plans_are_refused() {
        let sync = Synchronizer::new(50);
        let mut out = empty_input();
        let bad = gait(1, 10, vec![ramp([f64::NAN, 0.0], [0.0, 0.0], 10)]);
        assert!(matches!(
            sync.preview(&bad, &mut out),
            Err(SyncError::BadSegment { index: 0, .. })
        ));
        let bad = gait(11, 10, vec![ZmpSegment::hold([0.0; 2], 10)]);
        assert_eq!(sync.preview(&bad, &mut out), Err(SyncError::PhaseTick { tick: 11, ticks: 10 }));
        let bad = gait(5, 10, vec![ZmpSegment::hold([0.0; 2], 6)]);
        assert_eq!(
            sync.preview(&bad, &mut out),
            Err(SyncError::ShortPlan { covered: 6, phase: 10 })
        );
        let bad = gait(1, 10, vec![ZmpSegment::hold([0.0; 2], 0), ZmpSegment::hold([0.0; 2], 10)]);
        assert!(matches!(
            sync.preview(&bad, &mut out),
            Err(SyncError::BadSegment { index: 0, .. })
        ));
        assert!(matches!(sync.preview(&gait(1, 1, vec![]), &mut out), Err(SyncError::EmptyPlan)));
    }
}
