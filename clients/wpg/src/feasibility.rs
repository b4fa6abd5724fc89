//! Is the reference dynamically feasible? Tick by tick, a ZMP against the support polygon: the
//! stance sole in single support, the convex hull of both soles in double support
//! (docs/design.md §6; docs/offline.md, "Feasibility"). Used for the reference's cart-table ZMP
//! and for the whole-body ZMP of the IK's joint motion, written to `zmp.csv` and summarised by
//! step kind.

use nalgebra::Vector2;
pub use wpg_common::geometry::{Polygon, sole_corners};
use wpg_common::geometry::{rotate, support_polygon};
use wpg_common::msgs::{CartesianRef, FootPose, Side, Support, WalkState};

/// Margins of `p` \[m\] inside the sole at `pose`, in the sole's frame: (fore-aft, sideways), each
/// half the extent minus |offset|, negative beyond that edge.
pub fn sole_margins(pose: &FootPose, length: f64, width: f64, p: Vector2<f64>) -> (f64, f64) {
    let q = rotate(p - Vector2::new(pose.x, pose.y), -pose.yaw);
    (0.5 * length - q.x.abs(), 0.5 * width - q.y.abs())
}

/// Sole dimensions \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sole {
    pub length: f64,
    pub width: f64,
}

impl Sole {
    /// The support polygon of a tick's reference: the stance sole, or the hull of both.
    pub fn support_polygon(&self, r: &CartesianRef) -> Polygon {
        support_polygon(&r.sagittal, self.length, self.width)
    }

    /// Where `p` is relative to the support of the tick `r`.
    pub fn assess(&self, r: &CartesianRef, p: Vector2<f64>) -> Margins {
        let margin = self.support_polygon(r).margin(p);
        let (fore_aft, sideways) = match r.sagittal.support {
            Support::Single(side) => {
                sole_margins(&stance_pose(r, side), self.length, self.width, p)
            }
            Support::Double => (f64::NAN, f64::NAN),
        };
        Margins { margin, fore_aft, sideways }
    }
}

fn stance_pose(r: &CartesianRef, side: Side) -> FootPose {
    match side {
        Side::Left => r.sagittal.lfoot,
        Side::Right => r.sagittal.rfoot,
    }
}

/// A point against a tick's support polygon \[m\]; positive inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Margins {
    /// Signed margin to the support polygon ([`Polygon::margin`]).
    pub margin: f64,
    /// In single support, the margins to the stance sole's heel/toe and side edges; NaN in
    /// double support.
    pub fore_aft: f64,
    pub sideways: f64,
}

/// What a step does, for the summary by step kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum StepClass {
    /// Idle, or the weight shift before the first lift-off.
    Standing,
    /// The first step from rest.
    Starting,
    /// Constant speed, constant heading.
    Straight,
    /// The heading changes during the step.
    Turning,
    /// The template's CoM speed changes during the step (a stride command).
    SpeedChange,
    /// Stopping: decelerating steps and the closing step.
    Stopping,
}

impl StepClass {
    pub fn name(self) -> &'static str {
        match self {
            StepClass::Standing => "standing",
            StepClass::Starting => "starting",
            StepClass::Straight => "straight",
            StepClass::Turning => "turning",
            StepClass::SpeedChange => "speed change",
            StepClass::Stopping => "stopping",
        }
    }
}

/// Class of every tick of a run: by the step it belongs to.
pub fn classify(references: &[CartesianRef]) -> Vec<StepClass> {
    const SPEED_EPS: f64 = 1e-6; // [m/s]
    const HEADING_EPS: f64 = 1e-9; // [rad]
    let mut out = vec![StepClass::Standing; references.len()];
    let mut i = 0;
    while i < references.len() {
        let s = &references[i].sagittal;
        let mut j = i;
        while j < references.len()
            && references[j].sagittal.step == s.step
            && references[j].sagittal.state != WalkState::Idle
        {
            j += 1;
        }
        if j == i {
            i += 1;
            continue;
        }
        let (a, b) = (&references[i].sagittal, &references[j - 1].sagittal);
        let speed = |v: [f64; 2]| v[0].hypot(v[1]);
        let in_shift =
            |k: usize| references[k].sagittal.phase_ticks != references[j - 1].sagittal.phase_ticks;
        let class = match (a.state, b.state) {
            _ if a.step == 0 => StepClass::Standing,
            (WalkState::Stopping | WalkState::LastStep, _) | (_, WalkState::LastStep) => {
                StepClass::Stopping
            }
            (WalkState::Starting, _) if a.step == 1 => StepClass::Starting,
            _ if (b.heading - a.heading).abs() > HEADING_EPS
                || references[i..j].iter().any(|r| r.sagittal.heading_rate.abs() > HEADING_EPS) =>
            {
                StepClass::Turning
            }
            _ if (speed(b.com_sag_vel) - speed(a.com_sag_vel)).abs() > SPEED_EPS => {
                StepClass::SpeedChange
            }
            _ => StepClass::Straight,
        };
        for (k, c) in out.iter_mut().enumerate().take(j).skip(i) {
            *c = if in_shift(k) && a.step == 0 { StepClass::Standing } else { class };
        }
        i = j;
    }
    out
}

/// Ticks within `half_window` ticks of a support switch (k the first tick with the new
/// support: ticks k − half_window ..= k + half_window): the allowance around a switch, where a
/// cart-table ZMP — continuous in time — passes from one sole to the other.
pub fn near_support_switch(references: &[CartesianRef], half_window: usize) -> Vec<bool> {
    let n = references.len();
    let mut near = vec![false; n];
    for k in 1..n {
        if references[k].sagittal.support != references[k - 1].sagittal.support {
            let (lo, hi) = (k.saturating_sub(half_window), (k + half_window).min(n - 1));
            near[lo..=hi].iter_mut().for_each(|f| *f = true);
        }
    }
    near
}

/// Half of the allowance around a support switch \[s\]: 30 ms in all.
pub const SWITCH_HALF_WINDOW_S: f64 = 0.015;

/// One tick of `zmp.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct ZmpRow {
    pub class: StepClass,
    /// Within [`SWITCH_HALF_WINDOW_S`] of a support switch.
    pub near_switch: bool,
    /// The reference's cart-table ZMP (the preview controller's C·x, eq. 10), world xy \[m\].
    pub cart_table: Vector2<f64>,
    pub cart_table_margins: Margins,
    /// The whole-body ZMP of the IK's joint motion (centroidal momentum rate), world xy \[m\];
    /// `None` without the IK, or where the ground would have to pull.
    pub whole_body: Option<Vector2<f64>>,
    pub whole_body_margins: Option<Margins>,
    /// What the ground must supply besides: the free yaw moment about the ZMP \[N·m\] and the
    /// friction ratio |F_xy| / F_z \[-\] (NaN without the IK).
    pub yaw_moment: f64,
    pub friction_ratio: f64,
}

/// The ground reaction the IK's joint motion needs at one tick (from its centroidal
/// momentum rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundReaction {
    /// Whole-body ZMP, world xy \[m\]; `None` where the ground would have to pull.
    pub zmp: Option<Vector2<f64>>,
    /// Free moment about the vertical through the ZMP, τ_z = L̇_G,z − ((p − c) × F)_z \[N·m\].
    pub yaw_moment: f64,
    /// |F_xy| / F_z with F = Ṗ − m g⃗ \[-\]: the least friction coefficient that holds it.
    pub friction_ratio: f64,
}

impl GroundReaction {
    /// From a centroidal sample of the joint motion.
    pub fn of(s: &wpg_model::CentroidalSample) -> Self {
        let f = s.linear_momentum_rate;
        let (fx, fy, fz) = (f.x, f.y, s.normal_force);
        let yaw_moment = match s.zmp {
            Some(p) => {
                let (rx, ry) = (p.x - s.com.x, p.y - s.com.y);
                s.angular_momentum_rate.z - (rx * fy - ry * fx)
            }
            None => f64::NAN,
        };
        let friction_ratio = if fz > 0.0 { fx.hypot(fy) / fz } else { f64::INFINITY };
        GroundReaction { zmp: s.zmp, yaw_moment, friction_ratio }
    }
}

/// Header of `zmp.csv`, one row per tick: the commanded stride \[m\], the cart-table and
/// whole-body ZMP against the support polygon, margins positive inside \[m\] (fore-aft/sideways:
/// to the stance sole's edges, empty in double support; whole-body columns empty without the
/// IK).
pub const ZMP_HEADER: &str = "tick,t,state,step,stride,support,class,near_switch,zmp_ref_x,zmp_ref_y,cart_zmp_x,cart_zmp_y,cart_margin,cart_fore_aft,cart_sideways,wb_zmp_x,wb_zmp_y,wb_margin,wb_fore_aft,wb_sideways,wb_yaw_moment,wb_friction";

/// The feasibility of a run, tick by tick. `whole_body`: the ground reaction of the IK's motion
/// per tick (same length as `references`), if the run went through the IK.
pub fn assess_run(
    references: &[CartesianRef],
    whole_body: Option<&[GroundReaction]>,
    sole: Sole,
    dt: f64,
) -> Vec<ZmpRow> {
    let classes = classify(references);
    let near = near_support_switch(references, (SWITCH_HALF_WINDOW_S / dt).round() as usize);
    references
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let cart_table = Vector2::from(r.cart_table.zmp);
            let reaction = whole_body.and_then(|w| w.get(k).copied());
            let wb = reaction.and_then(|g| g.zmp);
            ZmpRow {
                class: classes[k],
                near_switch: near[k],
                cart_table,
                cart_table_margins: sole.assess(r, cart_table),
                whole_body: wb,
                whole_body_margins: wb.map(|p| sole.assess(r, p)),
                yaw_moment: reaction.map_or(f64::NAN, |g| g.yaw_moment),
                friction_ratio: reaction.map_or(f64::NAN, |g| g.friction_ratio),
            }
        })
        .collect()
}

/// Write one `zmp.csv` row.
pub fn write_zmp_row(
    w: &mut impl std::io::Write,
    r: &CartesianRef,
    row: &ZmpRow,
) -> std::io::Result<()> {
    let opt = |v: Option<f64>| v.filter(|v| v.is_finite()).map_or(String::new(), |v| v.to_string());
    let m = &row.cart_table_margins;
    let wb = row.whole_body_margins;
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.header.tick,
        r.header.t,
        r.sagittal.state.name(),
        r.sagittal.step,
        r.sagittal.stride_cmd,
        r.sagittal.support.letter(),
        row.class.name(),
        u8::from(row.near_switch),
        r.cart_table.zmp_ref[0],
        r.cart_table.zmp_ref[1],
        row.cart_table.x,
        row.cart_table.y,
        m.margin,
        opt(Some(m.fore_aft)),
        opt(Some(m.sideways)),
        opt(row.whole_body.map(|p| p.x)),
        opt(row.whole_body.map(|p| p.y)),
        opt(wb.map(|m| m.margin)),
        opt(wb.map(|m| m.fore_aft)),
        opt(wb.map(|m| m.sideways)),
        opt(Some(row.yaw_moment)),
        opt(Some(row.friction_ratio)),
    )
}

/// Worst margins \[m\] of one step class.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClassSummary {
    pub class: StepClass,
    pub ticks: usize,
    /// Worst margin away from support switches, and over every tick.
    pub cart_table: f64,
    pub cart_table_all: f64,
    /// Worst sideways margin in single support away from switches.
    pub cart_table_sideways: f64,
    pub whole_body: Option<f64>,
    pub whole_body_all: Option<f64>,
    /// Largest free yaw moment \[N·m\] and friction ratio \[-\] the motion asks of the ground.
    pub yaw_moment: f64,
    pub friction_ratio: f64,
}

/// The worst margins by step class, in the order of [`StepClass`].
pub fn summarise(rows: &[ZmpRow]) -> Vec<ClassSummary> {
    let mut out: Vec<ClassSummary> = Vec::new();
    for row in rows {
        let i = match out.iter().position(|c| c.class == row.class) {
            Some(i) => i,
            None => {
                out.push(ClassSummary {
                    class: row.class,
                    ticks: 0,
                    cart_table: f64::INFINITY,
                    cart_table_all: f64::INFINITY,
                    cart_table_sideways: f64::INFINITY,
                    whole_body: None,
                    whole_body_all: None,
                    yaw_moment: 0.0,
                    friction_ratio: 0.0,
                });
                out.len() - 1
            }
        };
        let c = &mut out[i];
        c.ticks += 1;
        if row.yaw_moment.is_finite() {
            c.yaw_moment = c.yaw_moment.max(row.yaw_moment.abs());
        }
        if row.friction_ratio.is_finite() {
            c.friction_ratio = c.friction_ratio.max(row.friction_ratio);
        }
        let m = row.cart_table_margins;
        c.cart_table_all = c.cart_table_all.min(m.margin);
        let min_opt = |a: Option<f64>, b: f64| Some(a.map_or(b, |a| a.min(b)));
        if let Some(wb) = row.whole_body_margins {
            c.whole_body_all = min_opt(c.whole_body_all, wb.margin);
        }
        if !row.near_switch {
            c.cart_table = c.cart_table.min(m.margin);
            if !m.sideways.is_nan() {
                c.cart_table_sideways = c.cart_table_sideways.min(m.sideways);
            }
            if let Some(wb) = row.whole_body_margins {
                c.whole_body = min_opt(c.whole_body, wb.margin);
            }
        }
    }
    out.sort_by_key(|c| c.class);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn margins_of_a_rotated_sole_and_of_a_hull() {
        let pose = FootPose { x: 1.0, y: 2.0, z: 0.0, yaw: std::f64::consts::FRAC_PI_2 };
        let sole = Polygon { vertices: sole_corners(&pose, 0.2, 0.1).to_vec() };
        // At the centre: half the width from the nearest (long) edge.
        assert!((sole.margin(Vector2::new(1.0, 2.0)) - 0.05).abs() < 1e-12);
        // The sole points along +y: 0.09 m ahead is 0.01 m from the toe, 0.11 m is 0.01 beyond.
        assert!((sole.margin(Vector2::new(1.0, 2.09)) - 0.01).abs() < 1e-12);
        assert!((sole.margin(Vector2::new(1.0, 2.11)) + 0.01).abs() < 1e-12);
        let (fa, sw) = sole_margins(&pose, 0.2, 0.1, Vector2::new(0.98, 2.09));
        assert!((fa - 0.01).abs() < 1e-12 && (sw - 0.03).abs() < 1e-12);
        // Two soles side by side 0.2 m apart: the hull spans between them.
        let l = FootPose { x: 0.0, y: 0.1, z: 0.0, yaw: 0.0 };
        let r = FootPose { y: -0.1, ..l };
        let mut pts = sole_corners(&l, 0.2, 0.1).to_vec();
        pts.extend(sole_corners(&r, 0.2, 0.1));
        let hull = Polygon::hull(&pts);
        assert_eq!(hull.vertices.len(), 4);
        assert!((hull.margin(Vector2::zeros()) - 0.1).abs() < 1e-12);
        assert!((hull.margin(Vector2::new(0.0, 0.16)) + 0.01).abs() < 1e-12);
    }
}
