//! The walking state machine (docs/design.md §3): Idle → Starting → Walking → Stopping →
//! LastStep → Idle, as pure transition functions.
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

/// Tolerance on speeds compared with the per-step speed change \[m/s\].
const SPEED_EPS: f64 = 1e-9;

/// Transition at an impact, the CoM moving at `speed_end` \[m/s\]: the kind of the step to
/// plan next (the state after it is that step's, [`walk_state`]), `None` when the robot then
/// stands (Idle).
pub fn next_step_kind(state: WalkState, speed_end: f64, model: &GaitModel) -> Option<StepKind> {
    match state {
        WalkState::Starting | WalkState::Walking => Some(StepKind::Walk),
        WalkState::Stopping if speed_end <= model.speed_change_per_step() + SPEED_EPS => {
            Some(StepKind::Closing)
        }
        WalkState::Stopping => Some(StepKind::Decelerate),
        WalkState::LastStep | WalkState::Idle => None,
    }
}

/// The walking state during a step of `kind`, `stopping` once a stop was taken during it.
pub fn walk_state(kind: StepKind, stopping: bool) -> WalkState {
    match (kind, stopping) {
        (StepKind::First | StepKind::Walk, true) | (StepKind::Decelerate, _) => WalkState::Stopping,
        (StepKind::First, false) => WalkState::Starting,
        (StepKind::Walk, false) => WalkState::Walking,
        (StepKind::Closing, _) => WalkState::LastStep,
    }
}

/// Decelerating steps needed before the closing step from speed `speed` \[m/s\].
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
        // The table above: (state before the impact, CoM speed) → state after it.
        let m = model();
        let dv = m.speed_change_per_step();
        let after = |state, speed| next_step_kind(state, speed, &m).map(|k| walk_state(k, false));
        assert_eq!(after(WalkState::Starting, 0.3), Some(WalkState::Walking));
        assert_eq!(after(WalkState::Walking, 0.3), Some(WalkState::Walking));
        assert_eq!(after(WalkState::Stopping, dv), Some(WalkState::LastStep));
        assert_eq!(after(WalkState::Stopping, dv + 0.01), Some(WalkState::Stopping));
        assert_eq!(after(WalkState::LastStep, 0.0), None);
        assert_eq!(next_step_kind(WalkState::Stopping, dv, &m), Some(StepKind::Closing));
        assert_eq!(next_step_kind(WalkState::Stopping, dv + 0.01, &m), Some(StepKind::Decelerate));
        // A stop taken during a first or walking step makes it a stopping one.
        assert_eq!(walk_state(StepKind::First, true), WalkState::Stopping);
        assert_eq!(walk_state(StepKind::Walk, true), WalkState::Stopping);
        assert_eq!(walk_state(StepKind::First, false), WalkState::Starting);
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
