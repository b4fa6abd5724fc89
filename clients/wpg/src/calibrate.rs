//! `wpg robot calibrate`: identify the swing leg's whole-body ZMP error on a robot, the
//! `[multibody]` section of its config (see `wpg_footstep::multibody`).
//!
//! A calibration walk (straight, a stride change, left and right turns up to 30°, a feet
//! distance change, a stop) runs offline through the whole-body IK without compensation; the
//! whole-body ZMP of the IK's motion (`wpg_model::whole_body_zmp`) minus the cart-table ZMP of
//! the same CoM motion is, at every single-support tick, the error e; the swing features φ of
//! that tick come from the published feet and template CoM, exactly as the planner predicts
//! them. W is the least-squares fit e ≈ W φ over the walk.

use anyhow::{Context, Result, bail};
use nalgebra::{SMatrix, SVector, Vector2};
use wpg_common::config::{MultibodyConfig, Scenario, ScriptCommand, Stack, Trigger};
use wpg_common::geometry::rotate;
use wpg_common::msgs::{CommandKind, FootPose, Side, Support};
use wpg_footstep::multibody::{SWING_FEATURES, features_at, zmp_error};
use wpg_model::{Stencil, ZmpSettings, whole_body_zmp};

use crate::robot::RobotBody;
use crate::sim::simulate;

/// The calibration walk: (step, command), stopped at its last step.
fn script() -> Vec<ScriptCommand> {
    let at = |step, kind| ScriptCommand { trigger: Trigger::Step(step), kind };
    let deg = |d: f64| CommandKind::Steer { phi: d.to_radians() };
    vec![
        ScriptCommand { trigger: Trigger::Tick(0), kind: CommandKind::Start },
        at(3, CommandKind::Stride { stride: 0.36 }),
        at(5, deg(20.0)),
        at(7, deg(-25.0)),
        at(9, CommandKind::FeetDistance { distance: 0.25 }),
        at(11, deg(30.0)),
        at(13, CommandKind::Stride { stride: 0.2 }),
        at(15, deg(-30.0)),
        at(17, CommandKind::Stride { stride: 0.42 }),
        at(20, deg(15.0)),
        at(22, CommandKind::Stop),
    ]
}

/// The fitted map and how well it explains the calibration walk.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub multibody: MultibodyConfig,
    /// Single-support ticks fitted.
    pub samples: usize,
    /// RMS of the error before and after subtracting the fit, stance frame (x, y) \[m\].
    pub rms_error: [f64; 2],
    pub rms_residual: [f64; 2],
}

/// Identify the `[multibody]` map of the robot of `stack` (its own `[multibody]` is ignored).
pub fn calibrate(stack: &Stack) -> Result<Calibration> {
    let mut stack = stack.clone();
    stack.robot.multibody = None;
    let dt = stack.gait.dt;
    let scenario = Scenario {
        path: stack.robot_path.clone(),
        description: "multibody calibration walk".into(),
        script: script(),
        end_idle_ticks: (0.5 / dt).round() as u64,
        max_ticks: (60.0 / dt).round() as u64,
        stack,
    };
    let stack = &scenario.stack;
    let run = simulate(&scenario, true).context("running the calibration walk")?;
    let body = RobotBody::load(&stack.robot, &stack.robot_path)?;
    let settings = ZmpSettings { gravity: stack.lateral.gravity, ..ZmpSettings::new(dt) };
    let wb = whole_body_zmp(&body.model, body.model.centroidal(), &run.joints, &settings)?;

    // Normal equations of the least-squares fit, one right-hand side per axis.
    let mut ata = SMatrix::<f64, SWING_FEATURES, SWING_FEATURES>::zeros();
    let mut atb = [SVector::<f64, SWING_FEATURES>::zeros(); 2];
    let mut rows: Vec<([f64; SWING_FEATURES], Vector2<f64>)> = Vec::new();
    let refs = &run.references;
    for k in 1..refs.len().saturating_sub(1) {
        let s = &refs[k].sagittal;
        let Support::Single(stance) = s.support else { continue };
        let (sample, Some(zmp)) = (&wb[k], wb[k].zmp) else { continue };
        if sample.stencil == Stencil::Boundary {
            continue;
        }
        let swing = stance.other();
        let foot = |r: &wpg_common::msgs::CartesianRef| -> FootPose {
            match swing {
                Side::Left => r.sagittal.lfoot,
                Side::Right => r.sagittal.rfoot,
            }
        };
        let stance_yaw = match stance {
            Side::Left => s.lfoot.yaw,
            Side::Right => s.rfoot.yaw,
        };
        let phi = features_at(
            &foot(&refs[k - 1]),
            &foot(&refs[k]),
            &foot(&refs[k + 1]),
            Vector2::from(s.com_sag),
            stance_yaw,
            dt,
            swing,
        );
        let e = rotate(zmp - sample.cart_table_zmp, -stance_yaw);
        let f = SVector::<f64, SWING_FEATURES>::from(phi);
        ata += f * f.transpose();
        atb[0] += f * e.x;
        atb[1] += f * e.y;
        rows.push((phi, e));
    }
    if rows.len() < 10 * SWING_FEATURES {
        bail!("the calibration walk gave only {} single-support samples", rows.len());
    }
    // A whisper of ridge regularisation keeps near-collinear features (Δ_y·a_z against σ·a_z
    // at a constant feet distance) from trading large opposite coefficients.
    let ridge = 1e-9 * ata.trace() / SWING_FEATURES as f64;
    ata += SMatrix::<f64, SWING_FEATURES, SWING_FEATURES>::identity() * ridge;
    let chol = ata.cholesky().context("the calibration features are degenerate")?;
    let wx = chol.solve(&atb[0]);
    let wy = chol.solve(&atb[1]);
    let multibody = MultibodyConfig { zmp_error_x: wx.into(), zmp_error_y: wy.into() };
    let n = rows.len() as f64;
    let (mut e2, mut r2) = ([0.0; 2], [0.0; 2]);
    for (phi, e) in &rows {
        let r = e - zmp_error(&multibody, phi);
        for a in 0..2 {
            e2[a] += e[a] * e[a];
            r2[a] += r[a] * r[a];
        }
    }
    Ok(Calibration {
        multibody,
        samples: rows.len(),
        rms_error: e2.map(|v| (v / n).sqrt()),
        rms_residual: r2.map(|v| (v / n).sqrt()),
    })
}

/// The `[multibody]` section of a robot config, commented, for `calibration`.
pub fn toml_section(c: &Calibration) -> String {
    let row = |w: &[f64; SWING_FEATURES]| {
        w.iter().map(|v| format!("{v:.6e}")).collect::<Vec<_>>().join(", ")
    };
    format!(
        "# Whole-body ZMP error of the swing leg, e = W·φ in the stance sole's frame, identified by\n\
         # `wpg robot calibrate` on a calibration walk through the IK ({} single-support ticks; RMS\n\
         # error {:.1} / {:.1} mm fore-aft / sideways, {:.1} / {:.1} mm after the fit). Features φ:\n\
         # swing-foot acceleration a [m/s²] (a_x, a_y, a_z, then times the side sign σ) and\n\
         # Δ_x·a_z, Δ_y·a_z with Δ its offset from the CoM [m] (wpg_footstep::multibody).\n\
         # Remove the section to walk without the multibody compensation.\n\
         [multibody]\n\
         # Row of W for e along the stance sole [m per feature unit].\n\
         zmp_error_x = [{}]\n\
         # Row of W for e across the stance sole [m per feature unit].\n\
         zmp_error_y = [{}]\n",
        c.samples,
        1e3 * c.rms_error[0],
        1e3 * c.rms_error[1],
        1e3 * c.rms_residual[0],
        1e3 * c.rms_residual[1],
        row(&c.multibody.zmp_error_x),
        row(&c.multibody.zmp_error_y),
    )
}
