//! The `[multibody]` section of every shipped robot config is what `wpg robot calibrate`
//! identifies on that robot today (not a stale or hand-typed copy), and it explains most of
//! the whole-body ZMP error it models. (Talos, installed by tests/run, is checked in
//! `robots.rs`.)

mod common;

#[test]
fn shipped_multibody_sections_are_fresh_calibrations() {
    for robot in ["humanoid28", "strider31"] {
        common::assert_fresh_calibration(robot);
    }
}
