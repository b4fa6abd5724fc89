//! Whole-walk properties of the sagittal plane on a COMAN+-like geometry.

use wpg_common::config::{GaitParams, LateralParams};
use wpg_common::geometry::{tangent, wrap_angle};
use wpg_common::msgs::{
    AckOutcome, Command, CommandAck, CommandKind, GaitState, Side, Support, WalkState,
};
use wpg_common::robot::GaitGeometry;
use wpg_footstep::{Footstep, GaitModel, Landing, TickEvents, landing_of, step_starting_next};

/// h = 0.8675 m ankle → CoM: the height at which 0.08 rad pairs with a 0.28 m stride.
const H_SAG: f64 = 0.8675;

fn params() -> GaitParams {
    GaitParams {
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
        accel_fraction: 0.95,
        sole_gap: 0.02,
        zmp_sole_margin: 0.015,
    }
}

const LATERAL: LateralParams =
    LateralParams { horizon: 200, q_zmp: 1e5, r_jerk: 1.0, gravity: 9.81 };

fn footstep() -> Footstep {
    let model = GaitModel::new(params(), GaitGeometry::coman_like(H_SAG + 0.069), &LATERAL);
    Footstep::new("r", model).unwrap()
}

/// Every tick's state, every landing and every acknowledgement of a run.
struct Run {
    states: Vec<GaitState>,
    landings: Vec<Landing>,
    acks: Vec<CommandAck>,
}

/// Start at tick 0, send `script` commands at the first tick of the given steps, stop after
/// `stop_after` landings (if any), run until Idle or `max_ticks`.
fn run(script: &[(u32, CommandKind)], stop_at_step: Option<u32>, max_ticks: u64) -> Run {
    let mut fs = footstep();
    let mut out = fs.empty_state();
    let mut ev = TickEvents::default();
    let mut r = Run { states: Vec::new(), landings: Vec::new(), acks: Vec::new() };
    let mut id = 0;
    let mut starting: Option<u32> = None;
    for tick in 0..max_ticks {
        let mut cmds = Vec::new();
        let mut send = |kind| {
            id += 1;
            cmds.push(Command { robot: "r".into(), id, kind });
        };
        if tick == 0 {
            send(CommandKind::Start);
        }
        if let Some(k) = starting {
            for (_, kind) in script.iter().filter(|(s, _)| *s == k) {
                send(*kind);
            }
            if stop_at_step == Some(k) {
                send(CommandKind::Stop);
            }
        }
        fs.next_tick(&cmds, &mut out, &mut ev);
        r.acks.extend(ev.acks.iter().cloned());
        r.landings.extend(ev.landing);
        r.states.push(out.clone());
        starting = step_starting_next(&out.sagittal);
        if tick > 10 && out.sagittal.state == WalkState::Idle {
            break;
        }
    }
    r
}

fn stride(a: &Landing, b: &Landing) -> f64 {
    (b.pose.x - a.pose.x).hypot(b.pose.y - a.pose.y)
}

#[test]
fn paper_numbers_steady_stride_speed_and_phase_bounds() {
    let r = run(&[], None, 1200);
    assert!(r.landings.len() >= 20, "{} landings", r.landings.len());
    // Steady state from the 4th landing: same-foot travel 0.28 m ± 1 mm.
    for w in r.landings.windows(3).skip(3) {
        assert_eq!(w[0].side, w[2].side);
        let s = stride(&w[0], &w[2]);
        assert!((s - 0.28).abs() < 1e-3, "stride {s}");
    }
    // CoM speed 0.35 m/s ± 0.01 and α bounds ±0.08 rad in steady walking.
    let steady: Vec<_> = r.states.iter().filter(|s| s.sagittal.step >= 4).collect();
    assert!(!steady.is_empty());
    for s in &steady {
        let v = s.sagittal.com_sag_vel[0].hypot(s.sagittal.com_sag_vel[1]);
        assert!((v - 0.35).abs() < 0.01, "speed {v}");
        assert!((s.sagittal.alpha_sag_max - 0.08).abs() < 2e-4, "{}", s.sagittal.alpha_sag_max);
        assert!((s.sagittal.alpha_sag_min + 0.08).abs() < 2e-4, "{}", s.sagittal.alpha_sag_min);
        assert!(s.sagittal.alpha_sag >= s.sagittal.alpha_sag_min - 1e-12);
        assert!(s.sagittal.alpha_sag <= s.sagittal.alpha_sag_max + 1e-12);
    }
    // Integer tick counting: every step lasts exactly D / dt = 40 ticks.
    for w in r.landings.windows(2) {
        assert_eq!(w[1].tick - w[0].tick, 40);
    }
    // The first step from rest: α_min = 0 (CoM over the ankles), half a stride of foot travel.
    let first = r.states.iter().find(|s| s.sagittal.step == 1).unwrap();
    assert!(first.sagittal.alpha_sag_min.abs() < 1e-12);
    let home_r = -0.2063 / 2.0;
    let l1 = r.landings[0];
    assert_eq!(l1.side, Side::Right);
    assert!(((l1.pose.x).hypot(l1.pose.y - home_r) - 0.14).abs() < 1e-3, "{:?}", l1.pose);
}

#[test]
fn paper_fig10_steering_returns_to_the_initial_heading() {
    let deg = |d: f64| CommandKind::Steer { phi: d.to_radians() };
    let script = [(5, deg(-30.0)), (13, deg(-30.0)), (19, deg(30.0)), (27, deg(30.0))];
    let r = run(&script, Some(31), 4000);
    assert_eq!(r.landings.len(), 32, "the walk lands 32 steps");
    let last = r.states.last().unwrap();
    assert_eq!(last.sagittal.state, WalkState::Idle);
    assert!(wrap_angle(last.sagittal.heading).to_degrees().abs() < 0.1);
    // Every steering command applies to the next step: the foot landing at the end of step
    // k+1 turns by φ relative to the previous landing.
    for (k, kind) in script {
        let CommandKind::Steer { phi } = kind else { unreachable!() };
        let turn = r.landings[k as usize].pose.yaw - r.landings[k as usize - 1].pose.yaw;
        assert!((wrap_angle(turn) - phi).abs() < 1e-9, "step {}: {} vs {}", k + 1, turn, phi);
        // … and no other step turns.
        let before = r.landings[k as usize - 1].pose.yaw - r.landings[k as usize - 2].pose.yaw;
        assert!(wrap_angle(before).abs() < 1e-12);
    }
    for a in &r.acks {
        assert!(
            !matches!(a.outcome, AckOutcome::Refused { .. } | AckOutcome::Clamped { .. }),
            "{a:?}"
        );
    }
}

/// The footholds of the published ZMP plan are where the feet land: at every tick of step k,
/// the first is step k's landing (the same foot, the same pose), and the ones after it are
/// the next steps' landings wherever no command comes in between; none while standing.
#[test]
fn the_planned_footholds_are_where_the_feet_land() {
    let deg = |d: f64| CommandKind::Steer { phi: d.to_radians() };
    let script = [(5, deg(-30.0)), (13, deg(-30.0)), (19, deg(30.0)), (27, deg(30.0))];
    let r = run(&script, Some(31), 4000);
    assert_eq!(r.landings.len(), 32);
    let same = |a: &wpg_common::msgs::FootPose, b: &wpg_common::msgs::FootPose| {
        (a.x - b.x).abs().max((a.y - b.y).abs()).max((a.z - b.z).abs()).max((a.yaw - b.yaw).abs())
    };
    let (mut checked, mut predicted) = (0, 0);
    for g in &r.states {
        let s = &g.sagittal;
        let footholds = &g.zmp_plan.footholds;
        if s.state == WalkState::Idle {
            assert!(footholds.is_empty(), "tick {}: {footholds:?}", g.header.tick);
            continue;
        }
        // Single support of step k ≥ 1: step k lands landings[k - 1].
        if !matches!(s.support, Support::Single(_)) || s.step == 0 {
            continue;
        }
        let k = s.step as usize;
        let first = footholds.first().expect("a step in progress has a foothold");
        let landing = &r.landings[k - 1];
        assert_eq!(first.side, landing.side, "tick {}", g.header.tick);
        assert!(same(&first.pose, &landing.pose) < 1e-12, "tick {}", g.header.tick);
        checked += 1;
        // Predicted footholds hold until the next command (the scripted steers and the stop).
        let next_command = script.iter().map(|(s, _)| *s as usize).chain([31]).find(|&c| c >= k);
        for (j, f) in footholds.iter().enumerate().skip(1) {
            let step = k + j;
            if next_command.is_some_and(|c| step > c) || step > r.landings.len() {
                break;
            }
            let l = &r.landings[step - 1];
            assert_eq!(f.side, l.side, "tick {}, step {step}", g.header.tick);
            assert!(same(&f.pose, &l.pose) < 1e-9, "tick {}, step {step}", g.header.tick);
            predicted += 1;
        }
    }
    assert!(checked > 32 * 20 && predicted > checked, "{checked} current, {predicted} predicted");
}

#[test]
fn a_command_given_during_step_k_changes_step_k_plus_1() {
    let r = run(&[(6, CommandKind::Stride { stride: 0.2 })], None, 900);
    let ack =
        r.acks.iter().find(|a| matches!(a.requested, Some(CommandKind::Stride { .. }))).unwrap();
    assert_eq!(ack.effective_step, 7);
    // Step 6's CoM advance is unchanged; step 7's is different.
    let advance = |k: u32| {
        let s: Vec<_> = r.states.iter().filter(|s| s.sagittal.step == k).collect();
        let (a, b) = (s.first().unwrap().sagittal.com_sag, s.last().unwrap().sagittal.com_sag);
        (b[0] - a[0]).hypot(b[1] - a[1])
    };
    assert!((advance(6) - advance(5)).abs() < 1e-9);
    assert!((advance(7) - advance(6)).abs() > 1e-3);
    // …and the stride converges to 0.2 m.
    let n = r.landings.len();
    assert!((stride(&r.landings[n - 3], &r.landings[n - 1]) - 0.2).abs() < 1e-3);
}

#[test]
fn out_of_range_commands_are_clamped_and_reported() {
    let script = [
        (3, CommandKind::Stride { stride: 0.9 }),
        (4, CommandKind::FeetDistance { distance: 0.05 }),
        (6, CommandKind::Steer { phi: 50f64.to_radians() }),
        (8, CommandKind::Steer { phi: f64::NAN }),
    ];
    let r = run(&script, None, 800);
    let ack = |pred: &dyn Fn(&CommandKind) -> bool| {
        r.acks.iter().find(|a| a.requested.as_ref().is_some_and(pred)).unwrap().clone()
    };
    let a = ack(&|k| matches!(k, CommandKind::Stride { .. }));
    assert!(matches!(a.outcome, AckOutcome::Clamped { applied, .. } if applied == 0.5), "{a:?}");
    let a = ack(&|k| matches!(k, CommandKind::FeetDistance { .. }));
    // 0.11 m sole + 0.02 m gap = 0.13 m < configured 0.15 m minimum
    assert!(matches!(a.outcome, AckOutcome::Clamped { applied, .. } if applied == 0.15), "{a:?}");
    let a = ack(&|k| matches!(k, CommandKind::Steer { phi } if *phi > 0.5));
    assert!(
        matches!(a.outcome, AckOutcome::Clamped { applied, .. } if (applied - 30f64.to_radians()).abs() < 1e-12),
        "{a:?}"
    );
    let a = ack(&|k| matches!(k, CommandKind::Steer { phi } if phi.is_nan()));
    assert!(matches!(a.outcome, AckOutcome::Refused { .. }), "{a:?}");
    // The walk went on.
    assert!(r.landings.len() > 15);
}

/// Steps whose heading changes: their template is a geometric path to the paper's CoM goal
/// (the preview controller, not the template, sets how the CoM turns).
fn turning_steps(states: &[GaitState]) -> std::collections::BTreeSet<u32> {
    let mut first = std::collections::BTreeMap::new();
    let mut turning = std::collections::BTreeSet::new();
    for s in states {
        let h = *first.entry(s.sagittal.step).or_insert(s.sagittal.heading);
        if (s.sagittal.heading - h).abs() > 1e-12 {
            turning.insert(s.sagittal.step);
        }
    }
    turning
}

#[test]
fn template_speed_changes_stay_within_eq19() {
    let deg = |d: f64| CommandKind::Steer { phi: d.to_radians() };
    let script = [
        (3, CommandKind::Stride { stride: 0.5 }),
        (6, deg(-30.0)),
        (9, deg(30.0)),
        (10, CommandKind::Stride { stride: 0.1 }),
        (12, deg(30.0)),
        (15, CommandKind::Stride { stride: 0.5 }),
    ];
    let r = run(&script, Some(18), 3000);
    let fs = footstep();
    let limit = fs.model().accel_limit;
    assert!((limit - 0.95 * 9.81 * 0.2105 / (2.0 * 0.9365)).abs() < 1e-12);
    let mut worst: f64 = 0.0;
    let turning = turning_steps(&r.states);
    assert_eq!(turning.len(), 3, "{turning:?}");
    for w in r.states.windows(2) {
        let (a, b) = (&w[0].sagittal, &w[1].sagittal);
        // along the heading, analytic, wherever the template changes speed on a straight step
        if !turning.contains(&b.step) {
            let acc = nalgebra::Vector2::from(b.com_sag_acc).dot(&tangent(b.heading));
            worst = worst.max(acc.abs());
            assert!(acc.abs() <= limit + 1e-9, "tick {}: {acc}", w[1].header.tick);
        }
        // no velocity jump: finite difference of the sagittal velocity (across re-centring of
        // the lateral frame the point moves laterally, its velocity does not)
        let dv = ((b.com_sag_vel[0] - a.com_sag_vel[0]).powi(2)
            + (b.com_sag_vel[1] - a.com_sag_vel[1]).powi(2))
        .sqrt();
        assert!(dv / 0.01 < 3.0, "tick {}: Δv {dv}", w[1].header.tick);
    }
    println!("peak sagittal acceleration {worst:.3} m/s² (limit {limit:.3})");
    assert_eq!(r.states.last().unwrap().sagittal.state, WalkState::Idle);
}

#[test]
fn stop_during_the_weight_shift_stands_again_and_feet_distance_applies() {
    // Stop before lift-off.
    let mut fs = footstep();
    let mut out = fs.empty_state();
    let mut ev = TickEvents::default();
    fs.next_tick(&[c(1, CommandKind::Start)], &mut out, &mut ev);
    fs.next_tick(&[], &mut out, &mut ev);
    assert_eq!(out.sagittal.state, WalkState::Starting);
    fs.next_tick(&[c(2, CommandKind::Stop)], &mut out, &mut ev);
    assert!(matches!(ev.acks[0].outcome, AckOutcome::Accepted { .. }));
    assert_eq!(out.sagittal.state, WalkState::Idle);
    assert_eq!(out.sagittal.support, Support::Double);
    // The feet distance command changes the gait.
    let r = run(&[(4, CommandKind::FeetDistance { distance: 0.3 })], None, 600);
    let n = r.landings.len();
    let (a, b) = (r.landings[n - 2].pose, r.landings[n - 1].pose);
    let lateral = ((b.x - a.x) * (-b.yaw.sin()) + (b.y - a.y) * b.yaw.cos()).abs();
    assert!((lateral - 0.3).abs() < 1e-9, "{lateral}");
    let early = (r.landings[2].pose.y - r.landings[1].pose.y).abs();
    assert!((early - 0.2063).abs() < 1e-9);
}

#[test]
fn commands_for_another_robot_or_in_the_wrong_state_are_refused() {
    let mut fs = footstep();
    let mut out = fs.empty_state();
    let mut ev = TickEvents::default();
    let other = Command { robot: "x".into(), id: 1, kind: CommandKind::Start };
    fs.next_tick(&[other], &mut out, &mut ev);
    assert!(
        matches!(&ev.acks[0].outcome, AckOutcome::Refused { reason } if reason.contains("\"x\""))
    );
    // A huge name is echoed as a bounded prefix.
    let huge = Command { robot: "y".repeat(100_000), id: 9, kind: CommandKind::Start };
    fs.next_tick(&[huge], &mut out, &mut ev);
    assert!(
        matches!(&ev.acks[0].outcome, AckOutcome::Refused { reason } if reason.len() < 200 && reason.contains("…")),
        "{:?}",
        ev.acks[0].outcome
    );
    assert_eq!(out.sagittal.state, WalkState::Idle);
    let steer = Command { robot: "r".into(), id: 2, kind: CommandKind::Steer { phi: 0.1 } };
    let stop = Command { robot: "r".into(), id: 3, kind: CommandKind::Stop };
    fs.next_tick(&[steer, stop], &mut out, &mut ev);
    assert!(ev.acks.iter().all(|a| matches!(a.outcome, AckOutcome::Refused { .. })));
}

#[test]
fn landings_read_off_the_published_states_equal_the_events() {
    let r = run(&[(3, CommandKind::Steer { phi: 0.2 })], Some(8), 1500);
    let read: Vec<Landing> =
        r.states.iter().filter_map(|s| landing_of(s.header.tick, &s.sagittal)).collect();
    assert_eq!(read, r.landings);
    assert_eq!(read.len(), 9);
}

#[test]
fn a_snapshot_resumes_the_walk_exactly() {
    let mut a = footstep();
    let mut out_a = a.empty_state();
    let mut ev = TickEvents::default();
    a.next_tick(&[c(1, CommandKind::Start)], &mut out_a, &mut ev);
    for i in 0..230 {
        let cmds = if i == 150 { vec![c(2, CommandKind::Steer { phi: -0.3 })] } else { vec![] };
        a.next_tick(&cmds, &mut out_a, &mut ev);
    }
    let mut bytes = Vec::new();
    a.snapshot(&mut bytes);
    let mut b = Footstep::restore(&bytes, "r", a.model()).unwrap();
    let mut out_b = b.empty_state();
    for _ in 0..400 {
        a.next_tick(&[], &mut out_a, &mut ev);
        b.next_tick(&[], &mut out_b, &mut ev);
        assert_eq!(out_a, out_b);
    }
    let other = GaitModel::new(
        GaitParams { step_ticks: 50, ..params() },
        GaitGeometry::coman_like(0.9365),
        &LATERAL,
    );
    assert!(Footstep::restore(&bytes, "r", &other).is_err());
    assert!(Footstep::restore(&bytes[..10], "r", a.model()).is_err());
}

/// A command of id `id`.
fn c(id: u64, kind: CommandKind) -> Command {
    Command { robot: "r".into(), id, kind }
}

/// A generator started (command id 1) 100 ticks ago, its output and events.
fn started() -> (Footstep, GaitState, TickEvents) {
    let mut fs = footstep();
    let mut out = fs.empty_state();
    let mut ev = TickEvents::default();
    fs.next_tick(&[c(1, CommandKind::Start)], &mut out, &mut ev);
    for _ in 0..100 {
        fs.next_tick(&[], &mut out, &mut ev);
    }
    (fs, out, ev)
}

#[test]
fn a_command_sent_twice_is_taken_once() {
    let (mut fs, mut out, mut ev) = started();
    let steer = c(2, CommandKind::Steer { phi: -0.2 });
    fs.next_tick(&[steer.clone(), steer.clone()], &mut out, &mut ev);
    // Every copy gets the first answer, later ones too (a client re-sending until it hears).
    let first = ev.acks[0].clone();
    assert!(matches!(first.outcome, AckOutcome::Accepted { .. }), "{first:?}");
    assert_eq!(
        (&ev.acks[1].outcome, ev.acks[1].effective_step),
        (&first.outcome, first.effective_step)
    );
    fs.next_tick(&[steer], &mut out, &mut ev);
    assert_eq!(
        (&ev.acks[0].outcome, ev.acks[0].effective_step),
        (&first.outcome, first.effective_step)
    );
    // Only one −0.2 rad is pending: the next step turns by −0.2, not −0.4.
    assert!((fs.predict_next().unwrap().steer + 0.2).abs() < 1e-12);
}

#[test]
fn another_command_under_a_taken_id_is_refused_and_the_id_keeps_its_first_answer() {
    // An operator who learnt an id (or guessed a script's) sends another command under it
    // first: the real one is refused, saying so, never answered with the first one's outcome.
    let (mut fs, mut out, mut ev) = started();
    fs.next_tick(&[c(7, CommandKind::Steer { phi: 0.1 })], &mut out, &mut ev);
    let first = ev.acks[0].clone();
    let walking = out.sagittal.state;
    fs.next_tick(&[c(7, CommandKind::Stop)], &mut out, &mut ev);
    let squatted = &ev.acks[0];
    assert_eq!(squatted.requested, Some(CommandKind::Stop));
    match &squatted.outcome {
        AckOutcome::Refused { reason } => {
            assert!(reason.contains("already taken by another command (Steer"), "{reason}")
        }
        o => panic!("a squatted id answered {o:?}"),
    }
    assert_eq!(out.sagittal.state, walking, "the squatted stop changed nothing");
    assert_ne!(walking, WalkState::Stopping);
    // The first command's copies still get its answer; the stop under a fresh id stops.
    fs.next_tick(&[c(7, CommandKind::Steer { phi: 0.1 })], &mut out, &mut ev);
    assert_eq!(ev.acks[0].outcome, first.outcome);
    fs.next_tick(&[c(8, CommandKind::Stop)], &mut out, &mut ev);
    assert!(matches!(ev.acks[0].outcome, AckOutcome::Accepted { .. }), "{:?}", ev.acks[0]);
    // A refused NaN sent again gets its first answer, not "another command".
    let nan = c(9, CommandKind::Stride { stride: f64::NAN });
    fs.next_tick(std::slice::from_ref(&nan), &mut out, &mut ev);
    let refused = ev.acks[0].outcome.clone();
    fs.next_tick(&[nan], &mut out, &mut ev);
    assert_eq!(ev.acks[0].outcome, refused);
    assert!(matches!(refused, AckOutcome::Refused { .. }));
}

#[test]
fn losing_the_last_holder_stops_the_walk_exactly_as_a_stop_command_and_refuses_starts() {
    // Reference: a stop command at the first tick of step 6.
    let commanded = run(&[], Some(6), 3000);
    // The deadman: the walk's last holder goes away at that same tick.
    let mut fs = footstep();
    let mut out = fs.empty_state();
    let mut ev = TickEvents::default();
    let mut states = Vec::new();
    let mut released_at = None;
    let start = [Command { robot: "r".into(), id: 1, kind: CommandKind::Start }];
    let mut starting = None;
    for tick in 0..3000u64 {
        if starting == Some(6) {
            fs.set_held(false);
        }
        fs.next_tick(if tick == 0 { &start } else { &[] }, &mut out, &mut ev);
        if let Some(note) = ev.released.take() {
            assert!(released_at.is_none(), "released twice");
            assert!(note.contains("decelerating step(s) and the closing step"), "{note}");
            released_at = Some(tick);
        }
        states.push(out.clone());
        starting = step_starting_next(&out.sagittal);
        if tick > 10 && out.sagittal.state == WalkState::Idle {
            break;
        }
    }
    let stop_tick = commanded
        .acks
        .iter()
        .find(|a| a.requested == Some(CommandKind::Stop))
        .map(|a| a.header.tick)
        .expect("the stop was acknowledged");
    assert_eq!(released_at, Some(stop_tick));
    assert_eq!(states.len(), commanded.states.len(), "same stopping steps, same length");
    assert!(states.iter().zip(&commanded.states).all(|(a, b)| a == b), "identical walks");
    assert_eq!(states.last().unwrap().sagittal.state, WalkState::Idle);

    // Nobody holds the walk: a start is refused, the robot stays standing.
    let again = Command { robot: "r".into(), id: 2, kind: CommandKind::Start };
    fs.next_tick(std::slice::from_ref(&again), &mut out, &mut ev);
    assert!(
        matches!(&ev.acks[0].outcome, AckOutcome::Refused { reason } if reason.contains("deadman")),
        "{:?}",
        ev.acks[0]
    );
    assert_eq!(out.sagittal.state, WalkState::Idle);
    // Held again, the same command (a fresh id) starts.
    fs.set_held(true);
    let held = Command { id: 3, ..again };
    fs.next_tick(&[held], &mut out, &mut ev);
    assert!(matches!(ev.acks[0].outcome, AckOutcome::Accepted { .. }), "{:?}", ev.acks[0]);
    assert_eq!(out.sagittal.state, WalkState::Starting);
}
