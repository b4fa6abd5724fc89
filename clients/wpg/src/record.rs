//! The offline run's files: `trajectory.csv`, `footsteps.csv`, `joints.csv` (written here,
//! row by row), and [`Table`] to read them (and `zmp.csv`, `sim.csv`) back by column name.

use std::io::{self, Write};
use std::path::Path;

use wpg_common::msgs::{CartesianRef, JointState};
use wpg_footstep::Landing;

/// Header of `trajectory.csv`, one row per tick (SI units, radians, world frame): the
/// reference CoM and its velocity (the pattern plus the multibody compensation), the first
/// preview stage's CoM acceleration, ZMP reference and the cart-table ZMP it tracks (eq. 10),
/// both soles, and the second stage's CoM offset (`comp_x, comp_y`: the pattern's CoM is
/// `com − comp`).
pub const TRAJECTORY_HEADER: &str = "tick,t,state,step,stance,alpha_sag,alpha_sag_min,alpha_sag_max,alpha_lat,heading,com_x,com_y,com_z,com_vx,com_vy,com_ax,com_ay,zmp_ref_x,zmp_ref_y,zmp_x,zmp_y,lfoot_x,lfoot_y,lfoot_z,lfoot_yaw,rfoot_x,rfoot_y,rfoot_z,rfoot_yaw,comp_x,comp_y";

/// Header of `footsteps.csv`, one row per landing.
pub const FOOTSTEPS_HEADER: &str = "step,tick,t,side,x,y,yaw";

/// Columns of `joints.csv` after the joint names.
pub const JOINTS_ERROR_COLUMNS: &str = "err_feet,err_com,err_waist,err_torso,err_posture";

/// One `trajectory.csv` row. Floats are written in Rust's shortest round-trip form, so the
/// file holds the exact values.
pub fn write_trajectory_row(w: &mut impl Write, r: &CartesianRef) -> io::Result<()> {
    let s = &r.sagittal;
    let c = &r.cart_table;
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.header.tick,
        r.header.t,
        s.state.name(),
        s.step,
        s.support.letter(),
        s.alpha_sag,
        s.alpha_sag_min,
        s.alpha_sag_max,
        r.alpha_lat,
        s.heading,
        r.com[0],
        r.com[1],
        r.com[2],
        r.com_vel[0],
        r.com_vel[1],
        c.com_acc[0],
        c.com_acc[1],
        c.zmp_ref[0],
        c.zmp_ref[1],
        c.zmp[0],
        c.zmp[1],
        s.lfoot.x,
        s.lfoot.y,
        s.lfoot.z,
        s.lfoot.yaw,
        s.rfoot.x,
        s.rfoot.y,
        s.rfoot.z,
        s.rfoot.yaw,
        r.compensation.com[0],
        r.compensation.com[1],
    )
}

/// One `footsteps.csv` row.
pub fn write_footstep_row(w: &mut impl Write, landing: &Landing, dt: f64) -> io::Result<()> {
    let p = &landing.pose;
    writeln!(
        w,
        "{},{},{},{},{},{},{}",
        landing.step,
        landing.tick,
        landing.tick as f64 * dt,
        landing.side.letter(),
        p.x,
        p.y,
        p.yaw
    )
}

/// Header of `joints.csv` for the joints `names`.
pub fn joints_header(names: &[String]) -> String {
    format!("tick,t,x,y,z,qx,qy,qz,qw,{},{JOINTS_ERROR_COLUMNS}", names.join(","))
}

/// One `joints.csv` row. `err_feet` is the larger of the soles' position error \[m\] and
/// orientation error \[rad\].
pub fn write_joints_row(w: &mut impl Write, j: &JointState) -> io::Result<()> {
    write!(w, "{},{}", j.header.tick, j.header.t)?;
    for v in j.base.position.iter().chain(j.base.orientation.iter()).chain(j.q.iter()) {
        write!(w, ",{v}")?;
    }
    let e = &j.errors;
    writeln!(
        w,
        ",{},{},{},{},{}",
        e.feet_position.max(e.feet_orientation),
        e.com,
        e.waist,
        e.torso,
        e.posture
    )
}

/// A CSV file of these (comma-separated, a header line, no quoting), by column name.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn read(path: &Path) -> io::Result<Table> {
        let text = std::fs::read_to_string(path)?;
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default().split(',').map(str::to_owned).collect();
        Ok(Table {
            header,
            rows: lines.map(|l| l.split(',').map(str::to_owned).collect()).collect(),
        })
    }

    /// The index of column `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// Column `name`'s cells (empty if there is no such column).
    pub fn column(&self, name: &str) -> Vec<&str> {
        match self.index(name) {
            Some(c) => self.rows.iter().map(|r| r.get(c).map_or("", String::as_str)).collect(),
            None => Vec::new(),
        }
    }

    /// Column `name` as numbers: an empty or unparsable cell is NaN.
    pub fn floats(&self, name: &str) -> Vec<f64> {
        self.column(name).iter().map(|v| v.parse().unwrap_or(f64::NAN)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_reads_back_by_column_name() {
        let path = std::env::temp_dir().join(format!("wpg-table-{}.csv", std::process::id()));
        std::fs::write(&path, "tick,x,cop\n0,1.5,\n1,-2e-3,0.25\n").unwrap();
        let t = Table::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(t.column("tick"), ["0", "1"]);
        assert_eq!(t.floats("x"), [1.5, -0.002]);
        let cop = t.floats("cop");
        assert!(cop[0].is_nan() && cop[1] == 0.25);
        assert!(t.column("nope").is_empty() && t.index("nope").is_none());
    }
}
