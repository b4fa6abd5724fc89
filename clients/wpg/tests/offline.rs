//! Whole-run properties of the offline pipeline on every shipped scenario, with the robot
//! model's own heights (issue: gait core).

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use wpg::feasibility::{Sole, StepClass, classify, near_support_switch};
use wpg::record::Table;
use wpg::sim::{ScenarioRun, simulate};
use wpg_common::config::Scenario;
use wpg_common::geometry::{tangent, wrap_angle};
use wpg_common::msgs::{CommandKind, WalkState};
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

/// Cart-table ZMP of the reference against the support polygon, every tick (issue
/// "References a robot can follow", item 2): inside the stance sole in single support with
/// at least 5 mm sideways, inside the hull of both soles in double support, except within
/// 15 ms of a support switch (30 ms around it); fore-aft inside the sole wherever the stride
/// allows it (≤ 0.4 m on humanoid28's 0.21 m sole), the excursion reported beyond.
#[test]
fn cart_table_zmp_stays_in_the_support_polygon() {
    for path in scenarios() {
        let (s, run) = run(&path);
        let g = &run.geometry;
        let sole = Sole { length: g.sole_length, width: g.sole_width };
        let half_window = (0.015 / s.stack.gait.dt).round() as usize;
        let near = near_support_switch(&run.references, half_window);
        let classes = classify(&run.references);
        let (mut worst, mut worst_side, mut worst_fore) = (f64::MAX, f64::MAX, f64::MAX);
        let mut excursion_steps = Vec::new();
        for (k, r) in run.references.iter().enumerate() {
            let m = sole.assess(r, Vector2::from(r.cart_table.zmp));
            if near[k] {
                continue;
            }
            let name = path.file_name().unwrap().to_string_lossy();
            let what = format!(
                "{name}: tick {} ({:?}, {})",
                r.header.tick,
                r.sagittal.support,
                classes[k].name()
            );
            worst_side = if m.sideways.is_nan() { worst_side } else { worst_side.min(m.sideways) };
            assert!(
                m.sideways.is_nan() || m.sideways >= 0.005,
                "{what}: sideways margin {}",
                m.sideways
            );
            if r.sagittal.stride_cmd <= 0.4 + 1e-9 {
                worst = worst.min(m.margin);
                assert!(
                    m.margin >= 0.0,
                    "{what}: ZMP {:?} outside the support polygon by {}",
                    r.cart_table.zmp,
                    -m.margin
                );
                if !m.fore_aft.is_nan() {
                    worst_fore = worst_fore.min(m.fore_aft);
                }
            } else if m.margin < 0.0 {
                excursion_steps.push((r.sagittal.step, -m.margin));
            }
        }
        excursion_steps.dedup_by(|a, b| {
            let same = a.0 == b.0;
            if same {
                b.1 = b.1.max(a.1);
            }
            same
        });
        println!(
            "{}: worst cart-table ZMP margin {worst:+.4} m (fore-aft {worst_fore:+.4}, sideways {worst_side:+.4}); strides > 0.4 m: {} step(s) out fore-aft, by {:?} m",
            path.file_name().unwrap().to_string_lossy(),
            excursion_steps.len(),
            excursion_steps.iter().map(|(k, e)| format!("step {k}: {e:.3}")).collect::<Vec<_>>()
        );
    }
}

#[test]
fn no_com_velocity_jump_anywhere() {
    // The cart-table identity c̈ = ω²(c − zmp) (eq. 6) with the CoM between the feet and the
    // ZMP on the soles bounds the horizontal CoM acceleration by
    //   (g / h_com) · ((d_max + w) / 2 + l / 2);
    // a velocity jump of Δv in one tick would show as Δv / dt (10 m/s² for 0.1 m/s at 100 Hz).
    for path in scenarios() {
        let (s, run) = run(&path);
        let g = &run.geometry;
        let p = &s.stack.gait;
        let grav = s.stack.lateral.gravity;
        let h_com = g.h_com();
        let bound =
            grav / h_com * (0.5 * (p.feet_distance_max + g.sole_width) + 0.5 * g.sole_length);
        let a_sag = p.accel_fraction * eq19_max_accel(grav, g.sole_length, h_com);
        let (mut worst, mut worst_sag, mut worst_fd, mut worst_id) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let classes = classify(&run.references);
        let turning: std::collections::BTreeSet<u32> = run
            .references
            .iter()
            .zip(&classes)
            .filter(|(_, c)| **c == StepClass::Turning)
            .map(|(r, _)| r.sagittal.step)
            .collect();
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
            // The template's own acceleration along the heading obeys eq. 19 in its speed
            // changes (straight steps: constant acceleration).
            if !turning.contains(&b.sagittal.step) {
                let sag = Vector2::from(b.sagittal.com_sag_acc).dot(&tangent(b.sagittal.heading));
                worst_sag = worst_sag.max(sag.abs());
                assert!(
                    sag.abs() <= a_sag + 1e-9,
                    "{}: tick {}: sagittal {sag} > {a_sag}",
                    path.display(),
                    b.header.tick
                );
            }
            // The published velocity is the derivative of the published position, and the
            // published ZMP is the cart-table ZMP of the published CoM.
            let fd = Vector2::new(b.com[0] - a.com[0], b.com[1] - a.com[1]) / p.dt;
            let mean = Vector2::new(a.com_vel[0] + b.com_vel[0], a.com_vel[1] + b.com_vel[1]) / 2.0;
            worst_fd = worst_fd.max((fd - mean).norm());
            let c = &b.cart_table;
            for axis in 0..2 {
                let zmp = c.com[axis] - h_com / grav * c.com_acc[axis];
                worst_id = worst_id.max((zmp - c.zmp[axis]).abs());
            }
        }
        assert!(
            worst_fd < 1e-3,
            "{}: velocity and position disagree by {worst_fd} m/s",
            path.display()
        );
        assert!(worst_id < 1e-12, "{}: ZMP ≠ c − (h/g) c̈ by {worst_id} m", path.display());
        println!(
            "{}: max |a_world| {worst:.3} m/s² (bound {bound:.3}), max template sagittal {worst_sag:.3} (eq. 19 × fraction: {a_sag:.3}), |v − Δx/Δt| ≤ {worst_fd:.1e}",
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
    // Lateral CoM swing ≈ ±2 cm at 0.35 m/s (sec. 8; docs/reference-code.md §12: 0.019 m).
    let swing = run
        .references
        .iter()
        .filter(|r| (8..12).contains(&r.sagittal.step))
        .map(|r| wpg_sync::lateral_offset(&r.sagittal, r.cart_table.com).abs())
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
            .map(|r| wpg_sync::lateral_offset(&r.sagittal, r.cart_table.com).abs())
            .fold(0.0, f64::max)
    };
    let (fast, slow) = (swing_at(40), swing_at(50));
    println!("lateral swing: D = 0.4 s {fast:.4} m, D = 0.5 s {slow:.4} m");
    assert!(fast < slow);
    // docs/reference-code.md §12: ≈ 0.019 m at 0.4 s, ≈ 0.027 m at 0.5 s.
    assert!((fast - 0.019).abs() < 0.003 && (slow - 0.027).abs() < 0.004, "{fast} {slow}");
}

/// The signed margin \[m\] of `p` in the convex hull of `points`, by brute force: a pair of
/// points is a hull edge when every point lies on its left; the margin is the least signed
/// distance to those edges (the same convention as `feasibility::Polygon::margin`, computed
/// without its monotone chain).
fn hull_margin(points: &[Vector2<f64>], p: Vector2<f64>) -> f64 {
    let mut margin = f64::INFINITY;
    for (i, a) in points.iter().enumerate() {
        for (j, b) in points.iter().enumerate() {
            let e = b - a;
            if i == j || e.norm() < 1e-12 {
                continue;
            }
            let left = |q: &Vector2<f64>| (e.x * (q.y - a.y) - e.y * (q.x - a.x)) / e.norm();
            if points.iter().all(|q| left(q) >= -1e-12) {
                margin = margin.min(left(&p));
            }
        }
    }
    margin
}

/// The CoM acceleration \[m/s²\] of the preview controller's cart (eq. 9: a triple integrator
/// whose jerk is constant over each tick) from its positions alone: such a path is a C² cubic
/// spline in time, so the second differences satisfy the spline relation
/// (a_{k−1} + 4a_k + a_{k+1}) / 6 = (c_{k+1} − 2c_k + c_{k−1}) / dt², solved here for a with
/// a_0 = a_{n−1} = 0. The file does not start or end exactly at rest (the preview reacts to the
/// plan from the first tick on), but an error at an end fades by 2 − √3 ≈ 0.27 per tick:
/// [`SPLINE_EDGE`] ticks in, it is below 1e-12 m/s².
const SPLINE_EDGE: usize = 25;

fn cart_acceleration(c: &[Vector2<f64>], dt: f64) -> Vec<Vector2<f64>> {
    let n = c.len();
    let mut a = vec![Vector2::zeros(); n];
    // Thomas algorithm on the tridiagonal system of the interior ticks 1..n−1.
    let (mut diag, mut rhs) = (vec![4.0; n], vec![Vector2::zeros(); n]);
    for k in 1..n - 1 {
        rhs[k] = 6.0 * (c[k + 1] - 2.0 * c[k] + c[k - 1]) / (dt * dt);
    }
    for k in 2..n - 1 {
        let w = 1.0 / diag[k - 1];
        diag[k] -= w;
        rhs[k] = rhs[k] - rhs[k - 1] * w;
    }
    for k in (1..n - 1).rev() {
        a[k] = (rhs[k] - a[k + 1]) / diag[k];
    }
    a
}

/// The bound of `cart_table_zmp_stays_in_the_support_polygon`, read from the files `wpg sim`
/// writes: as `zmp.csv` states it, and recomputed from `trajectory.csv` alone — the pattern's
/// CoM (`com − comp`), its acceleration from the positions ([`cart_acceleration`]),
/// ZMP = c − (h/g) c̈ (eq. 6), the stance sole from the foot pose columns or the hull of both
/// soles.
#[test]
fn cart_table_bound_holds_in_zmp_csv_and_recomputed_from_trajectory_csv() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("wpg-zmp-files");
    for path in scenarios() {
        let (s, run) = run(&path);
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let dir = out.join(&name);
        wpg::sim::write_outputs(&s, &run, &dir, false).unwrap();
        let zmp = Table::read(&dir.join("zmp.csv")).unwrap();
        let traj = Table::read(&dir.join("trajectory.csv")).unwrap();
        assert_eq!(zmp.rows.len(), traj.rows.len(), "{name}");
        let stride = zmp.floats("stride");
        let (dt, grav) = (s.stack.gait.dt, s.stack.lateral.gravity);
        let h = run.geometry.h_com();
        let (len, wid) = (run.geometry.sole_length, run.geometry.sole_width);
        let half_window = (0.015 / dt).round() as usize;

        // (a) zmp.csv as written.
        let near = zmp.column("near_switch");
        let (margin, sideways) = (zmp.floats("cart_margin"), zmp.floats("cart_sideways"));
        for k in 0..zmp.rows.len() {
            if near[k] == "1" {
                continue;
            }
            assert!(
                sideways[k].is_nan() || sideways[k] >= 0.005,
                "{name}: zmp.csv row {k}: sideways {}",
                sideways[k]
            );
            if stride[k] <= 0.4 + 1e-9 {
                assert!(margin[k] >= 0.0, "{name}: zmp.csv row {k}: margin {}", margin[k]);
            }
        }

        // (b) from trajectory.csv.
        let col = |n: &str| traj.floats(n);
        let (cx, cy, qx, qy) = (col("com_x"), col("com_y"), col("comp_x"), col("comp_y"));
        let pattern: Vec<Vector2<f64>> =
            (0..cx.len()).map(|k| Vector2::new(cx[k] - qx[k], cy[k] - qy[k])).collect();
        let (zx, zy) = (col("zmp_x"), col("zmp_y"));
        let stance = traj.column("stance");
        let foot = |side: &str, k: usize| {
            let v = |c: &str| traj.floats(&format!("{side}foot_{c}"))[k];
            (Vector2::new(v("x"), v("y")), v("yaw"))
        };
        let corners = |(c, yaw): (Vector2<f64>, f64)| {
            let (sn, cs) = yaw.sin_cos();
            [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(a, b)| {
                let (x, y) = (a * 0.5 * len, b * 0.5 * wid);
                c + Vector2::new(cs * x - sn * y, sn * x + cs * y)
            })
        };
        let n = pattern.len();
        let switch: Vec<bool> = (0..n)
            .map(|k| {
                let lo = k.saturating_sub(half_window).max(1);
                (lo..=(k + half_window).min(n - 1)).any(|j| stance[j] != stance[j - 1])
            })
            .collect();
        let acc = cart_acceleration(&pattern, dt);
        let (mut worst_fd, mut worst, mut worst_side) = (0.0f64, f64::MAX, f64::MAX);
        for k in SPLINE_EDGE..n - SPLINE_EDGE {
            let p = pattern[k] - h / grav * acc[k];
            worst_fd = worst_fd.max((p - Vector2::new(zx[k], zy[k])).norm());
            if switch[k] {
                continue;
            }
            let (m, side) = match stance[k] {
                "L" | "R" => {
                    let (c, yaw) = foot(if stance[k] == "L" { "l" } else { "r" }, k);
                    let (sn, cs) = yaw.sin_cos();
                    let d = p - c;
                    let q = Vector2::new(cs * d.x + sn * d.y, -sn * d.x + cs * d.y);
                    let (fore, side) = (0.5 * len - q.x.abs(), 0.5 * wid - q.y.abs());
                    (fore.min(side), Some(side))
                }
                _ => {
                    let mut pts = corners(foot("l", k)).to_vec();
                    pts.extend(corners(foot("r", k)));
                    (hull_margin(&pts, p), None)
                }
            };
            if let Some(side) = side {
                worst_side = worst_side.min(side);
                assert!(
                    side >= 0.005 - 1e-6,
                    "{name}: tick {k}: recomputed sideways margin {side}"
                );
            }
            if stride[k] <= 0.4 + 1e-9 {
                worst = worst.min(m);
                assert!(m >= -1e-6, "{name}: tick {k}: recomputed ZMP {p:?} outside by {}", -m);
            }
        }
        assert!(worst_fd < 1e-6, "{name}: recomputed ZMP {worst_fd} m from zmp_x/zmp_y");
        println!(
            "{name}: recomputed from trajectory.csv: worst margin {worst:+.4} m, sideways {worst_side:+.4} m; |recomputed − zmp.csv| ≤ {worst_fd:.1e} m"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}
