//! The walking state machine (DESIGN §3): Idle → Starting → Walking → Stopping → LastStep →
//! Idle, as pure transition functions.
//!
//! | state | impact | stop command |
//! |---|---|---|
//! | Idle | – | refused (already idle) |
//! | Starting | → Walking, plan a walking step | during the weight shift: back to Idle at once; in the first step: → Stopping |
//! | Walking | plan a walking step | → Stopping, the current step goes on |
//! | Stopping | → LastStep with the closing step if the CoM is slow enough to stop within one step at the eq. 19 deceleration, else a decelerating step | refused (already stopping) |
//! | LastStep | → Idle | refused |

use wpg_common::msgs::WalkState;

use crate::plan::{GaitModel, StepKind};

/// What happens at the end of a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PhaseEnd {
    pub state: WalkState,
    /// The step to plan next; `None` when the robot stands.
    pub next_kind: Option<StepKind>,
}

/// Tolerance on speeds compared with the per-step speed change [m/s].
const SPEED_EPS: f64 = 1e-9;

/// Transition at an impact, the CoM moving at `speed_end` [m/s].
pub fn on_phase_end(state: WalkState, speed_end: f64, model: &GaitModel) -> PhaseEnd {
    match state {
        WalkState::Starting | WalkState::Walking => {
            PhaseEnd { state: WalkState::Walking, next_kind: Some(StepKind::Walk) }
        }
        WalkState::Stopping => {
            if speed_end <= model.speed_change_per_step() + SPEED_EPS {
                PhaseEnd { state: WalkState::LastStep, next_kind: Some(StepKind::Closing) }
            } else {
                PhaseEnd { state: WalkState::Stopping, next_kind: Some(StepKind::Decelerate) }
            }
        }
        WalkState::LastStep | WalkState::Idle => {
            PhaseEnd { state: WalkState::Idle, next_kind: None }
        }
    }
}

/// Kind of the step the next impact will plan.
pub fn next_step_kind(state: WalkState, speed_end: f64, model: &GaitModel) -> Option<StepKind> {
    on_phase_end(state, speed_end, model).next_kind
}

/// Decelerating steps needed before the closing step from speed `speed` [m/s].
pub fn steps_to_stop(speed: f64, model: &GaitModel) -> u32 {
    let dv = model.speed_change_per_step();
    let mut v = speed;
    let mut n = 0;
    while v > dv + SPEED_EPS {
        v -= dv;
        n += 1;
    }
    n
}

/// What a stop command does.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StopRequest {
    Refused(String),
    /// Still in the double-support weight shift: stand again at once (nothing has lifted).
    AbortStart,
    /// Finish the current step, then decelerate and close.
    Stopping,
}

/// Transition on a stop command; `in_shift`: the weight shift before the first lift-off.
pub fn on_stop(state: WalkState, in_shift: bool) -> StopRequest {
    match state {
        WalkState::Idle => StopRequest::Refused("already Idle".into()),
        WalkState::Starting if in_shift => StopRequest::AbortStart,
        WalkState::Starting | WalkState::Walking => StopRequest::Stopping,
        WalkState::Stopping | WalkState::LastStep => {
            StopRequest::Refused(format!("already {}", state.name()))
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use wpg_common::config::{GaitParams, LateralParams};
    use wpg_common::msgs::Side;
    use wpg_common::robot::GaitGeometry;

    pub(crate) fn model() -> GaitModel {
        let params = GaitParams {
            dt: 0.01,
            step_ticks: 40,
            ds_ticks: 8,
            shift_ticks: 80,
            clearance: 0.05,
            stride_initial: 0.28,
            stride_min: 0.0,
            stride_max: 0.5,
            feet_distance_initial: 0.2063,
            feet_distance_min: 0.15,
            feet_distance_max: 0.35,
            steer_max: 30f64.to_radians(),
            first_swing: Side::Right,
            accel_fraction: 1.0,
            sole_gap: 0.02,
            zmp_sole_margin: 0.015,
        };
        let lateral = LateralParams { horizon: 200, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.81 };
        GaitModel::new(params, GaitGeometry::coman_like(0.9365), &lateral)
    }

    #[test]
    fn impact_transitions() {
        let m = model();
        let dv = m.speed_change_per_step();
        assert_eq!(
            on_phase_end(WalkState::Starting, 0.3, &m),
            PhaseEnd { state: WalkState::Walking, next_kind: Some(StepKind::Walk) }
        );
        assert_eq!(on_phase_end(WalkState::Walking, 0.3, &m).next_kind, Some(StepKind::Walk));
        assert_eq!(
            on_phase_end(WalkState::Stopping, dv, &m),
            PhaseEnd { state: WalkState::LastStep, next_kind: Some(StepKind::Closing) }
        );
        assert_eq!(
            on_phase_end(WalkState::Stopping, dv + 0.01, &m),
            PhaseEnd { state: WalkState::Stopping, next_kind: Some(StepKind::Decelerate) }
        );
        assert_eq!(
            on_phase_end(WalkState::LastStep, 0.0, &m),
            PhaseEnd { state: WalkState::Idle, next_kind: None }
        );
    }

    #[test]
    fn stop_transitions() {
        assert!(matches!(on_stop(WalkState::Idle, false), StopRequest::Refused(_)));
        assert_eq!(on_stop(WalkState::Starting, true), StopRequest::AbortStart);
        assert_eq!(on_stop(WalkState::Starting, false), StopRequest::Stopping);
        assert_eq!(on_stop(WalkState::Walking, false), StopRequest::Stopping);
        assert!(matches!(on_stop(WalkState::Stopping, false), StopRequest::Refused(_)));
        assert!(matches!(on_stop(WalkState::LastStep, false), StopRequest::Refused(_)));
    }

    #[test]
    fn decelerating_steps_follow_eq19() {
        let m = model();
        // a_lim = 9.81 · 0.2105 / (2 · 0.9365) = 1.1025 m/s²; a_lim·D = 0.441 m/s per step.
        let dv = m.speed_change_per_step();
        assert!((dv - 0.441).abs() < 1e-3);
        assert_eq!(steps_to_stop(0.35, &m), 0);
        assert_eq!(steps_to_stop(0.625, &m), 1);
        assert_eq!(steps_to_stop(2.5 * dv, &m), 2);
    }
}
