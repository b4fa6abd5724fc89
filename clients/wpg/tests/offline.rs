//! Whole-run properties of the offline pipeline on every shipped scenario, with the robot
//! model's own heights (issue: gait core).

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use wpg::sim::{ScenarioRun, simulate};
use wpg_common::config::Scenario;
use wpg_common::geometry::{left_normal, tangent, wrap_angle};
use wpg_common::msgs::{CartesianRef, CommandKind, FootPose, Side, Support, WalkState};
use wpg_footstep::limits::eq19_max_accel;

fn scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios");
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn run(path: &Path) -> (Scenario, ScenarioRun) {
    let s = Scenario::load(path).unwrap_or_else(|e| panic!("{e}"));
    let r = simulate(&s, false).unwrap_or_else(|e| panic!("{e:#}"));
    (s, r)
}

/// Lateral coordinate of a foot in the lateral controller's frame, and the half-extent of its
/// sole along the path's lateral axis.
fn foot_lateral(r: &CartesianRef, f: &FootPose, length: f64, width: f64) -> (f64, f64) {
    let s = &r.sagittal;
    let l = s.lateral_origin
        + (Vector2::new(f.x, f.y) - Vector2::from(s.com_sag)).dot(&left_normal(s.heading));
    let rel = f.yaw - s.heading;
    (l, 0.5 * length * rel.sin().abs() + 0.5 * width * rel.cos().abs())
}

#[test]
fn zmp_stays_on_the_soles() {
    // Within the lateral extent of the two soles at all times, within the stance sole except
    // within 60 ms of a contact change (impact, lift-off from or touch-down into double
    // support): there is no double support while stepping, so the tracked ZMP must cross from
    // one sole to the other around the impact.
    for path in scenarios() {
        let (s, run) = run(&path);
        let g = &run.geometry;
        let margin_ticks = (0.06 / s.stack.gait.dt).round() as i64;
        let changes: Vec<i64> = run
            .references
            .windows(2)
            .filter(|w| {
                let (a, b) = (&w[0].sagittal, &w[1].sagittal);
                a.support != b.support || a.step != b.step
            })
            .map(|w| w[1].header.tick as i64)
            .collect();
        let near_change = |tick: i64| changes.iter().any(|c| (tick - c).abs() <= margin_ticks);
        let (mut worst_both, mut worst_stance) = (f64::MIN, f64::MIN);
        for r in &run.references {
            let zmp = r.lateral.zmp;
            let (ll, hl) = foot_lateral(r, &r.sagittal.lfoot, g.sole_length, g.sole_width);
            let (lr, hr) = foot_lateral(r, &r.sagittal.rfoot, g.sole_length, g.sole_width);
            let lo = (ll - hl).min(lr - hr);
            let hi = (ll + hl).max(lr + hr);
            let out_both = (lo - zmp).max(zmp - hi);
            worst_both = worst_both.max(out_both);
            assert!(
                out_both <= 0.0,
                "{}: tick {}: ZMP {zmp} outside both soles [{lo}, {hi}]",
                path.display(),
                r.header.tick
            );
            if let Support::Single(side) = r.sagittal.support {
                let (l, h) = if side == Side::Left { (ll, hl) } else { (lr, hr) };
                let out = (zmp - l).abs() - h;
                if !near_change(r.header.tick as i64) {
                    worst_stance = worst_stance.max(out);
                    assert!(
                        out <= 0.0,
                        "{}: tick {}: ZMP {zmp} off the stance sole {l} ± {h}",
                        path.display(),
                        r.header.tick
                    );
                }
            }
        }
        println!(
            "{}: worst ZMP margin to both soles {:+.4} m, to the stance sole (away from contact changes) {:+.4} m (negative = inside)",
            path.file_name().unwrap().to_string_lossy(),
            worst_both,
            worst_stance
        );
    }
}

#[test]
fn no_com_velocity_jump_anywhere() {
    // Bound on the world-frame horizontal CoM acceleration, from the configuration:
    //   sagittal CoM point  a_sag ≤ accel_fraction · g l / (2 h_com)          (eq. 19)
    //   lateral LIPM        |ÿ| = (g / h_com)|y − zmp| ≤ (g / h_com)(d_max + w) / 2
    //                       (the CoM stays between the feet, the ZMP on the soles)
    //   path curvature      |ċ|·ψ̇ ≤ v_max · (15/8) φ_max / D   (minimum-jerk heading blend)
    // A velocity jump of Δv in one tick would show as Δv / dt (10 m/s² for 0.1 m/s at 100 Hz).
    for path in scenarios() {
        let (s, run) = run(&path);
        let g = &run.geometry;
        let p = &s.stack.gait;
        let grav = s.stack.lateral.gravity;
        let h_com = g.h_com();
        let a_sag = p.accel_fraction * eq19_max_accel(grav, g.sole_length, h_com);
        let a_lat = grav / h_com * 0.5 * (p.feet_distance_max + g.sole_width);
        let v_max = p.stride_max / (2.0 * p.step_duration())
            + p.accel_fraction * eq19_max_accel(grav, g.sole_length, h_com) * p.step_duration();
        let a_turn = v_max * 15.0 / 8.0 * p.steer_max / p.step_duration();
        let bound = a_sag + a_lat + a_turn;
        let (mut worst, mut worst_sag, mut worst_fd) = (0.0f64, 0.0f64, 0.0f64);
        for w in run.references.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let acc = Vector2::new(b.com_vel[0] - a.com_vel[0], b.com_vel[1] - a.com_vel[1]) / p.dt;
            worst = worst.max(acc.norm());
            assert!(
                acc.norm() <= bound,
                "{}: tick {}: |a| = {} > {bound}",
                path.display(),
                b.header.tick,
                acc.norm()
            );
            // The sagittal plane's own CoM acceleration obeys eq. 19.
            let sag = Vector2::from(b.sagittal.com_sag_acc).dot(&tangent(b.sagittal.heading));
            worst_sag = worst_sag.max(sag.abs());
            assert!(
                sag.abs() <= a_sag + 1e-9,
                "{}: tick {}: sagittal {sag} > {a_sag}",
                path.display(),
                b.header.tick
            );
            // The published velocity is the derivative of the published position.
            let fd = Vector2::new(b.com[0] - a.com[0], b.com[1] - a.com[1]) / p.dt;
            let mean = Vector2::new(a.com_vel[0] + b.com_vel[0], a.com_vel[1] + b.com_vel[1]) / 2.0;
            worst_fd = worst_fd.max((fd - mean).norm());
        }
        assert!(
            worst_fd < 1e-3,
            "{}: velocity and position disagree by {worst_fd} m/s",
            path.display()
        );
        println!(
            "{}: max |a_world| {worst:.3} m/s² (bound {bound:.3}), max sagittal {worst_sag:.3} (eq. 19 × fraction: {a_sag:.3}), |v − Δx/Δt| ≤ {worst_fd:.1e}",
            path.file_name().unwrap().to_string_lossy()
        );
    }
}

#[test]
fn paper_fig10_lands_32_steps_and_returns_to_its_heading() {
    let path = scenarios().into_iter().find(|p| p.ends_with("paper_fig10.toml")).unwrap();
    let (s, run) = run(&path);
    assert_eq!(run.landings.len(), 32);
    assert_eq!(run.final_state(), WalkState::Idle);
    let last = run.references.last().unwrap();
    assert!(wrap_angle(last.sagittal.heading).to_degrees().abs() < 0.1);
    // Each steering command turns the next step's landing by the commanded angle.
    for cmd in &s.script {
        if let (wpg_common::config::Trigger::Step(k), CommandKind::Steer { phi }) =
            (cmd.trigger, cmd.kind)
        {
            let (a, b) = (run.landings[k as usize - 1].pose, run.landings[k as usize].pose);
            assert!((wrap_angle(b.yaw - a.yaw) - phi).abs() < 1e-9, "step {}", k + 1);
        }
    }
    // Steady stride on this model: 0.28 m ± 1 mm, between the turns (steps 8 to 12).
    for k in 8..12 {
        let (a, b) = (run.landings[k - 2].pose, run.landings[k].pose);
        let stride = (b.x - a.x).hypot(b.y - a.y);
        assert!((stride - 0.28).abs() < 1e-3, "stride {stride} at step {}", k + 1);
    }
    // Lateral CoM swing ≈ ±2 cm at 0.35 m/s (sec. 8; REFERENCE-CODE 11.4: 0.019 m).
    let swing = run
        .references
        .iter()
        .filter(|r| (8..12).contains(&r.sagittal.step))
        .map(|r| (r.lateral.y - r.sagittal.lateral_origin).abs())
        .fold(0.0, f64::max);
    assert!((0.015..0.025).contains(&swing), "lateral swing {swing}");
}

#[test]
fn faster_gait_swings_less() {
    // Sec. 8: "the faster the gait velocity, the smaller the lateral swings of the CoM": at
    // the same stride, shorter steps.
    let path = scenarios().into_iter().find(|p| p.ends_with("hardware_steer10.toml")).unwrap();
    let base = Scenario::load(&path).unwrap();
    let swing_at = |ticks: u32| {
        let mut s = base.clone();
        s.stack.gait.step_ticks = ticks;
        s.script.retain(|c| !matches!(c.kind, CommandKind::Steer { .. }));
        let run = simulate(&s, false).unwrap();
        run.references
            .iter()
            .filter(|r| (4..8).contains(&r.sagittal.step))
            .map(|r| (r.lateral.y - r.sagittal.lateral_origin).abs())
            .fold(0.0, f64::max)
    };
    let (fast, slow) = (swing_at(40), swing_at(50));
    println!("lateral swing: D = 0.4 s {fast:.4} m, D = 0.5 s {slow:.4} m");
    assert!(fast < slow);
    // REFERENCE-CODE 11.4: ≈ 0.019 m at 0.4 s, ≈ 0.027 m at 0.5 s.
    assert!((fast - 0.019).abs() < 0.003 && (slow - 0.027).abs() < 0.004, "{fast} {slow}");
}
